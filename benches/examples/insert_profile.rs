//! Repeats one insertion case for profiling (`perf record`), printing ms per frame:
//! `cargo run --release -p echovox-benches --example insert_profile -- NN_MEAN clean 1 50`
//! (case NN_MEAN | NN_LATEST | NN_LATEST_fan | LN_MEAN | LN_MEAN_fan | LN_MAX | STICK,
//! path clean | plus, threads, repetitions of the 21-frame sweep).
use echovox_benches::{grid_for, sweep};
use echovox_core::volume::{Compounding, Fan, HoleFill, Interpolation, Options, Reconstructor, DEFAULT_MAX_BYTES};
use std::time::Instant;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let case = args.get(1).map_or("NN_MEAN", |s| s.as_str());
    let plus = args.get(2).is_some_and(|s| s == "plus");
    let threads: usize = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(1);
    let reps: usize = args.get(4).and_then(|s| s.parse().ok()).unwrap_or(20);
    let (frame, poses) = sweep(21);
    let grid = grid_for(&poses, 820, 616, 0.5);
    let fan = Fan { origin: [380.0, 20.0], angles_deg: [-45.0, 45.0], radius_start: 120.0, radius_stop: 360.0 };
    let (interpolation, compounding, fan) = match case {
        "NN_LATEST" => (Interpolation::Nearest, Compounding::Latest, None),
        "NN_LATEST_fan" => (Interpolation::Nearest, Compounding::Latest, Some(fan)),
        "LN_MEAN" => (Interpolation::Linear, Compounding::Mean, None),
        "LN_MEAN_fan" => (Interpolation::Linear, Compounding::Mean, Some(fan)),
        "LN_MAX" => (Interpolation::Linear, Compounding::Maximum, None),
        _ => (Interpolation::Nearest, Compounding::Mean, None),
    };
    let clip = fan.map(|_| [192.0, 16.0, 420.0, 580.0]);
    let opts = Options { interpolation, compounding, fan, clip, plus_compatible: plus, ..Options::default() };
    let mut r =
        Reconstructor::<u8>::new(grid, opts.clone(), 820, 616, 1, None, Some(threads), DEFAULT_MAX_BYTES).unwrap();
    if case == "STICK" {
        for p in &poses {
            r.insert(&frame, p).unwrap();
        }
    }
    let mut times = Vec::new();
    for _ in 0..reps {
        let t = Instant::now();
        if case == "STICK" {
            r.fill_holes(&[HoleFill::Stick { length_limit: 9, sticks: 1 }]).unwrap();
            times.push(t.elapsed().as_secs_f64() * 1e3);
            continue;
        }
        let _ = t;
        // the sweep inserted again into a new reconstruction that holds it once (so that
        // PLUS's accumulation never saturates), as benches/compare.py measures
        let mut r =
            Reconstructor::<u8>::new(grid, opts.clone(), 820, 616, 1, None, Some(threads), DEFAULT_MAX_BYTES).unwrap();
        for p in &poses {
            r.insert(&frame, p).unwrap();
        }
        let t = Instant::now();
        for p in &poses {
            r.insert(&frame, p).unwrap();
        }
        times.push(t.elapsed().as_secs_f64() * 1e3 / poses.len() as f64);
    }
    times.sort_by(f64::total_cmp);
    println!(
        "{case} {} {threads}t: median {:.3} ms{}",
        if plus { "plus" } else { "clean" },
        times[times.len() / 2],
        if case == "STICK" { "" } else { " per frame" }
    );
}
