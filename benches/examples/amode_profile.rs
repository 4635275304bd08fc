//! Repeats the echo detection of one 30 x 1500 int16 frame (the criterion bench's) for a profiler:
//! `cargo run --release -p echovox-benches --example amode_profile -- [onset|peak] [repeats]`.
use echovox_core::amode::detect::{DetectorOptions, Echo, EchoDetector, Method};
use std::hint::black_box;
use std::time::Instant;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let method = match args.get(1).map(|s| s.as_str()) {
        Some("peak") => Method::Peak,
        _ => Method::Onset,
    };
    let repeats: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(20000);
    let f = echovox_benches::amode_frame();
    let windows: Vec<[f64; 2]> = (0..30).map(|l| [1.0 + 0.5 * l as f64, 9.0 + 0.5 * l as f64]).collect();
    let mut d = EchoDetector::new(DetectorOptions { method, ..Default::default() }, 30, 1500, Some(&windows)).unwrap();
    let mut out = vec![Echo::NONE; 30];
    let mut t = Vec::with_capacity(repeats);
    for _ in 0..repeats {
        let t0 = Instant::now();
        d.detect(black_box(&f), &mut out).unwrap();
        t.push(t0.elapsed().as_secs_f64() * 1e6);
    }
    t.sort_by(|a, b| a.total_cmp(b));
    println!(
        "{:?}: median {:.1} us per frame over {repeats}, {} of 30 valid",
        method,
        t[t.len() / 2],
        out.iter().filter(|e| e.valid).count()
    );
}
