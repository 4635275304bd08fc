use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use echovox_benches::{grid_for, sweep};
use echovox_core::volume::{Compounding, Fan, HoleFill, Interpolation, Options, Reconstructor, DEFAULT_MAX_BYTES};

fn bench(c: &mut Criterion) {
    let (frame, poses) = sweep(21);
    // frames fully inside the grid, as when the grid is sized from the sweep
    let grid = grid_for(&poses, 820, 616, 0.5);
    let fan = Fan { origin: [380.0, 20.0], angles_deg: [-45.0, 45.0], radius_start: 120.0, radius_stop: 360.0 };
    let cases = [
        ("NN_MEAN", Interpolation::Nearest, Compounding::Mean, None),
        ("NN_LATEST_fan", Interpolation::Nearest, Compounding::Latest, Some(fan)),
        ("LN_MEAN_fan", Interpolation::Linear, Compounding::Mean, Some(fan)),
        ("LN_MAX", Interpolation::Linear, Compounding::Maximum, None),
    ];
    let mut g = c.benchmark_group("insert_820x616_uint8");
    g.sample_size(10);
    g.throughput(Throughput::Elements(poses.len() as u64));
    for (name, interpolation, compounding, fan) in cases {
        for plus in [false, true] {
            for threads in [1, 2] {
                let opts = Options { interpolation, compounding, fan, plus_compatible: plus, ..Options::default() };
                let label = format!("{name}/{}/{threads}t", if plus { "plus" } else { "clean" });
                g.bench_function(&label, |b| {
                    b.iter_batched_ref(
                        || {
                            Reconstructor::<u8>::new(
                                grid,
                                opts.clone(),
                                820,
                                616,
                                1,
                                None,
                                Some(threads),
                                DEFAULT_MAX_BYTES,
                            )
                            .unwrap()
                        },
                        |r| {
                            for p in &poses {
                                r.insert(&frame, p).unwrap();
                            }
                            r.frames_inserted()
                        },
                        criterion::BatchSize::LargeInput,
                    )
                });
            }
        }
    }
    g.finish();
    let mut r = Reconstructor::<u8>::new(
        grid,
        Options { plus_compatible: true, ..Options::default() },
        820,
        616,
        1,
        None,
        Some(1),
        DEFAULT_MAX_BYTES,
    )
    .unwrap();
    for p in &poses {
        r.insert(&frame, p).unwrap();
    }
    let mut h = c.benchmark_group(format!("fill_holes_{}x{}x{}", grid.dims[0], grid.dims[1], grid.dims[2]));
    h.sample_size(10);
    for threads in [1usize, 2] {
        h.bench_function(format!("STICK_9_1/{threads}t"), |b| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            b.iter(|| pool.install(|| r.fill_holes(&[HoleFill::Stick { length_limit: 9, sticks: 1 }]).unwrap().1))
        });
    }
    h.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
