use super::*;

fn translate(x: f64, y: f64, z: f64) -> [f64; 16] {
    [1.0, 0.0, 0.0, x, 0.0, 1.0, 0.0, y, 0.0, 0.0, 1.0, z, 0.0, 0.0, 0.0, 1.0]
}

fn grid() -> Grid {
    Grid { origin: [0.0; 3], spacing: [1.0; 3], dims: [8, 6, 5] }
}

fn opts(plus: bool, interpolation: Interpolation, compounding: Compounding) -> Options {
    Options { interpolation, compounding, plus_compatible: plus, ..Options::default() }
}

#[test]
fn frame_in_a_plane_lands_on_that_plane() {
    for plus in [false, true] {
        let mut r = Reconstructor::<u8>::new(
            grid(),
            opts(plus, Interpolation::Nearest, Compounding::Mean),
            4,
            3,
            1,
            None,
            Some(2),
            DEFAULT_MAX_BYTES,
        )
        .unwrap();
        let frame: Vec<u8> = (1..=12).collect();
        r.insert(&frame, &translate(2.0, 1.0, 3.0)).unwrap();
        let (data, acc) = r.snapshot();
        let acc = acc.as_f32();
        for y in 0..3 {
            for x in 0..4 {
                let v = (3 * 6 + (y + 1)) * 8 + (x + 2);
                assert_eq!(data[v], frame[y * 4 + x], "plus={plus} x={x} y={y}");
                assert!(acc[v] > 0.0);
            }
        }
        assert_eq!(acc.iter().filter(|a| **a > 0.0).count(), 12);
    }
}

#[test]
fn mean_of_two_frames() {
    for plus in [false, true] {
        let mut r = Reconstructor::<u8>::new(
            grid(),
            opts(plus, Interpolation::Nearest, Compounding::Mean),
            2,
            2,
            1,
            None,
            None,
            DEFAULT_MAX_BYTES,
        )
        .unwrap();
        r.insert(&[10, 20, 30, 40], &translate(1.0, 1.0, 1.0)).unwrap();
        r.insert(&[20, 40, 60, 81], &translate(1.0, 1.0, 1.0)).unwrap();
        let (data, _) = r.snapshot();
        let v = (6 + 1) * 8 + 1;
        assert_eq!(&data[v..v + 2], &[15, 30]);
        // 121 / 2 = 60.5: the double path rounds, PLUS truncates
        assert_eq!(data[v + 8 + 1], if plus { 60 } else { 61 });
    }
}

#[test]
fn thread_count_does_not_change_a_bit() {
    let g = Grid { origin: [-5.0, -5.0, -5.0], spacing: [0.7, 0.6, 0.5], dims: [30, 25, 28] };
    let frame: Vec<u16> = (0..40 * 30).map(|i| ((i * 37) % 1000) as u16).collect();
    let poses: Vec<[f64; 16]> = (0..9)
        .map(|k| {
            let a = 0.3 + 0.1 * k as f64;
            let (s, c) = a.sin_cos();
            [0.3 * c, 0.0, -s, 1.0 + 0.2 * k as f64, 0.3 * s, 0.0, c, -2.0, 0.0, 0.3, 0.0, -4.0, 0.0, 0.0, 0.0, 1.0]
        })
        .collect();
    for plus in [false, true] {
        for interp in [Interpolation::Nearest, Interpolation::Linear] {
            for comp in [Compounding::Mean, Compounding::Maximum, Compounding::Latest] {
                let run = |threads| {
                    let mut r = Reconstructor::<u16>::new(
                        g,
                        opts(plus, interp, comp),
                        40,
                        30,
                        1,
                        None,
                        Some(threads),
                        DEFAULT_MAX_BYTES,
                    )
                    .unwrap();
                    for p in &poses {
                        r.insert(&frame, p).unwrap();
                    }
                    let (d, a) = r.snapshot();
                    (d, a.as_f32())
                };
                let one = run(1);
                assert!(one.1.iter().any(|a| *a > 0.0));
                assert_eq!(one, run(3), "plus={plus} {interp:?} {comp:?}");
            }
        }
    }
}

#[test]
fn bad_input_is_refused() {
    let o = Options::default();
    assert!(Reconstructor::<u8>::new(
        Grid { dims: [0, 1, 1], ..grid() },
        o.clone(),
        2,
        2,
        1,
        None,
        None,
        DEFAULT_MAX_BYTES
    )
    .is_err());
    let err = Reconstructor::<u8>::new(
        Grid { spacing: [0.001; 3], dims: [100_000, 100_000, 40_000], ..grid() },
        o.clone(),
        2,
        2,
        1,
        None,
        None,
        DEFAULT_MAX_BYTES,
    )
    .err()
    .unwrap();
    assert!(err.0.contains("100000 x 100000 x 40000") && err.0.contains("coarser spacing"), "{}", err.0);
    let mut r = Reconstructor::<u8>::new(grid(), o, 2, 2, 1, None, None, DEFAULT_MAX_BYTES).unwrap();
    assert!(r.insert(&[1, 2, 3], &translate(0.0, 0.0, 0.0)).unwrap_err().0.contains("frame must hold"));
    let mut nan = translate(0.0, 0.0, 0.0);
    nan[3] = f64::NAN;
    assert!(r.insert(&[1, 2, 3, 4], &nan).unwrap_err().0.contains("non-finite"));
    let mut flat = translate(0.0, 0.0, 0.0);
    flat[5] = 0.0;
    assert!(r.insert(&[1, 2, 3, 4], &flat).unwrap_err().0.contains("singular"));
    assert!(Reconstructor::<u8>::new(
        grid(),
        opts(false, Interpolation::Nearest, Compounding::Importance),
        2,
        2,
        1,
        None,
        None,
        DEFAULT_MAX_BYTES
    )
    .is_err());
}

#[test]
fn fan_and_clip_masks() {
    // a 21 x 21 frame with a fan from (10, 0), +-30 degrees, radius 5..15
    let fan = Fan { origin: [10.0, 0.0], angles_deg: [-30.0, 30.0], radius_start: 5.0, radius_stop: 15.0 };
    let o = Options { fan: Some(fan), ..Options::default() };
    let rows = clean_insert::CleanRows::new(&o, 21, 21);
    let n = rows.pixels();
    // area of the annular sector: (pi/3) / 2 * (15^2 - 5^2) ~ 104.7 pixels
    assert!((90..=120).contains(&n), "{n}");
    let clipped =
        clean_insert::CleanRows::new(&Options { clip: Some([2.0, 3.0, 4.0, 5.0]), ..Options::default() }, 21, 21);
    assert_eq!(clipped.pixels(), 20);
}
