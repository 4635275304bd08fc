//! Times the recording codec on one 1280 x 720 colour frame of a textured, noisy scene:
//! `cargo run --release -p echovox-benches --example deflate_profile [strips]`, in turns with
//! zlib on the same frame.

use std::time::Instant;

fn main() {
    let strips: usize = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(1);
    let (w, h) = (1280usize, 720usize);
    let mut frame = vec![0u8; w * h * 3];
    let mut x = 1u64;
    for (i, v) in frame.iter_mut().enumerate() {
        let (col, row) = ((i / 3) % w, (i / 3) / w);
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        let noise = ((x >> 60) as f64 - 7.5) * 0.8;
        let scene = 90.0 + 40.0 * (col as f64 / 70.0).sin() * (row as f64 / 55.0).cos();
        *v = (scene + noise).clamp(0.0, 255.0) as u8;
    }
    // in turns with zlib (zlib-rs, the backend flate2 builds here) at level 1, its fastest
    // matching level, on the same frame: medians of 30 turns each and their ratio
    let (mut ours, mut zlib) = (Vec::new(), Vec::new());
    let (mut size, mut zsize) = (0, 0);
    for _ in 0..30 {
        let t = Instant::now();
        let (c, _) = echovox_core::codec::deflate_frame(&frame, strips, 1, true, 1).unwrap();
        ours.push(t.elapsed().as_secs_f64());
        size = c.len();
        let t = Instant::now();
        let mut z = flate2::write::ZlibEncoder::new(Vec::with_capacity(frame.len()), flate2::Compression::new(1));
        std::io::Write::write_all(&mut z, &frame).unwrap();
        zsize = z.finish().unwrap().len();
        zlib.push(t.elapsed().as_secs_f64());
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let (best, ours_med, zlib_med) =
        (ours.iter().cloned().fold(f64::INFINITY, f64::min), median(&mut ours), median(&mut zlib));
    let t = Instant::now();
    let a = echovox_core::codec::adler32(1, &frame);
    println!("adler32 alone {:.2} ms ({a:x})", t.elapsed().as_secs_f64() * 1e3);
    println!(
        "{strips} strips: {:.2} ms per frame median, {:.2} at best ({:.0} MB/s), {:.1}% of the pixels; \
        zlib level 1 (one thread) {:.2} ms median, {:.1}%; ratio {:.1}x",
        ours_med * 1e3,
        best * 1e3,
        frame.len() as f64 / best / 1e6,
        100.0 * size as f64 / frame.len() as f64,
        zlib_med * 1e3,
        100.0 * zsize as f64 / frame.len() as f64,
        zlib_med / ours_med
    );
}
