//! Times the pieces of 25-point ICP on the tibia for a profiler, from files written by
//! numpy (`tofile`): vertices (f64 n x 3), faces (u32 m x 3), points (f64 k x 25 x 3) and
//! initial poses (f64 k x 16):
//! `cargo run --release -p echovox-benches --example icp_profile -- DIR [mm] [repeats]`
//! (DIR/v.bin, f.bin, p{mm}.bin, i{mm}.bin).
use echovox_benches::{direction, read_f64, read_mesh, triangle_centre, uniform};
use echovox_core::geometry::transform_point;
use echovox_core::register::icp::{icp, Correspondence, IcpOptions};
use echovox_core::register::track::{BoneTracker, TrackerOptions};
use echovox_core::spatial::band::BandOptions;
use echovox_core::spatial::surface::SurfaceModel;
use std::hint::black_box;
use std::time::Instant;

/// One timed ICP call (a function of its own, for `callgrind --toggle-collect=*timed_icp*`).
#[inline(never)]
fn timed_icp(model: &SurfaceModel, p: &[[f64; 3]], m: &[f64; 16], o: &IcpOptions) {
    black_box(icp(model, p, m, None, o).unwrap());
}

/// One tracker over the frames (a function of its own, for callgrind).
#[inline(never)]
fn timed_track(model: &SurfaceModel, frames: &[[f64; 3]], t: &[f64], pose0: &[f64; 16], o: TrackerOptions) {
    let mut tracker = BoneTracker::new(pose0, o).unwrap();
    for (f, &tt) in frames.chunks_exact(25).zip(t) {
        black_box(tracker.update(model, f, None, tt).unwrap());
    }
}

/// Closest points of `q` (a function of its own, for callgrind).
#[inline(never)]
fn timed_queries(model: &SurfaceModel, q: &[[f64; 3]]) {
    for p in q {
        black_box(model.closest(*p, 5.0));
    }
}

fn median(mut t: Vec<f64>) -> f64 {
    t.sort_by(|a, b| a.total_cmp(b));
    t[t.len() / 2]
}

/// The least of the passes' times (the machine is shared: the least is the least disturbed).
fn least(t: &[f64]) -> f64 {
    t.iter().copied().fold(f64::INFINITY, f64::min)
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let dir = &args[1];
    let mm = args.get(2).map_or("1", |s| s.as_str());
    let repeats: usize = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(20);
    let (v, f) = read_mesh(dir);
    let pts: Vec<[f64; 3]> =
        read_f64(&format!("{dir}/p{mm}.bin")).chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
    let inits: Vec<[f64; 16]> =
        read_f64(&format!("{dir}/i{mm}.bin")).chunks_exact(16).map(|c| c.try_into().unwrap()).collect();
    let mut model = SurfaceModel::new(&v, &f).unwrap();
    let cell =
        model.mean_edge() * std::env::var("ECHOVOX_CELL").ok().and_then(|s| s.parse::<f64>().ok()).unwrap_or(1.0);
    model.set_band(Some(BandOptions { reach: 5.0, cell, memory_limit: 1 << 30, build_after: 0 })).unwrap();
    // ECHOVOX_PROFILE_PROBLEMS=k: the first k problems only, the band built where they reach
    // (for callgrind)
    let limit: Option<usize> = std::env::var("ECHOVOX_PROFILE_PROBLEMS").ok().and_then(|s| s.parse().ok());
    if limit.is_none() {
        let t0 = Instant::now();
        let st = model.build_band().unwrap();
        println!(
            "band built in {:.2} s: {} cells, {:.1} candidates per cell, {:.1} MiB",
            t0.elapsed().as_secs_f64(),
            st.cells,
            st.candidates as f64 / st.cells as f64,
            st.bytes as f64 / 1048576.0
        );
    }
    // ECHOVOX_PROFILE_PAIRS=walk: walked pairs (exact ones otherwise)
    let walk = std::env::var("ECHOVOX_PROFILE_PAIRS").is_ok_and(|s| s == "walk");
    let correspondence = if walk { Correspondence::Walk } else { Correspondence::Mesh };
    let o = IcpOptions { tolerance: 1e-4, correspondence, ..Default::default() };
    let problems: Vec<(&[[f64; 3]], [f64; 16])> =
        pts.chunks_exact(25).zip(inits.iter().copied()).take(limit.unwrap_or(usize::MAX)).collect();
    // a first pass builds the blocks the problems reach (when the band is built on use)
    for (p, m) in &problems {
        black_box(icp(&model, p, m, None, &o).unwrap());
    }
    // the queries of the first pairing, warm
    let mut t = Vec::new();
    for _ in 0..repeats * 5 {
        let t0 = Instant::now();
        for (p, m) in &problems {
            for q in p.iter() {
                black_box(model.closest(transform_point(m, q), 10.0));
            }
        }
        t.push(t0.elapsed().as_secs_f64() * 1e9 / (problems.len() * 25) as f64);
    }
    println!(
        "closest, the first pairing's queries: {:.0} ns per query (least pass {:.0} ns)",
        median(t.clone()),
        least(&t)
    );
    if args.get(4).is_some_and(|s| s == "random") {
        // 200,000 points within 5 mm of the surface: a triangle's centre and a random direction
        let mut next = uniform(1);
        let q: Vec<[f64; 3]> = (0..200_000)
            .map(|_| {
                let c = triangle_centre(&v, &f, &mut next);
                let u = direction(&mut next);
                let s = next() * 5.0;
                std::array::from_fn(|k| c[k] + s * u[k])
            })
            .collect();
        if std::env::var("ECHOVOX_PROFILE_WARM").is_ok() {
            // the first 2,000 in cell order (a few blocks), for callgrind
            let mut sorted = q.clone();
            sorted.sort_by_key(|p| model.band_order_key(*p));
            let few = &sorted[..2000];
            timed_queries(&model, few);
            timed_queries(&model, few);
            return;
        }
        for _ in 0..repeats {
            let t0 = Instant::now();
            black_box(model.closest_columns(&q, 5.0, true).unwrap());
            let many = t0.elapsed().as_secs_f64();
            if std::env::var("ECHOVOX_PROFILE_COLUMNS").is_ok() {
                println!("columns {:.2} M/s", 0.2 / many);
                continue;
            }
            let mut sorted = q.clone();
            sorted.sort_by_key(|p| model.band_order_key(*p));
            let t0 = Instant::now();
            for p in &sorted {
                black_box(model.closest(*p, 5.0));
            }
            let bare = t0.elapsed().as_secs_f64();
            let few = &sorted[..2000];
            let t0 = Instant::now();
            for _ in 0..100 {
                for p in few {
                    black_box(model.closest(*p, 5.0));
                }
            }
            let warm = t0.elapsed().as_secs_f64() / 0.2;
            println!(
                "random within 5 mm: closest_many {:.2} M/s, bare queries in cell order {:.2} M/s, 2,000 \
                of them 100 times {:.2} M/s",
                0.2 / many,
                0.2 / bare,
                1.0 / warm
            );
        }
        return;
    }
    let only_warm = args.get(4).is_some_and(|s| s == "warm");
    if args.get(4).is_some_and(|s| s == "track") {
        // compare.py's swinging tibia (DIR/frames.bin k x 25 x 3, t.bin, pose0.bin)
        let frames: Vec<[f64; 3]> =
            read_f64(&format!("{dir}/frames.bin")).chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
        let t = read_f64(&format!("{dir}/t.bin"));
        let pose0: [f64; 16] = read_f64(&format!("{dir}/pose0.bin")).try_into().unwrap();
        // walked pairs (the default) and exact ones in turns; ECHOVOX_PROFILE_PAIRS=walk or mesh:
        // that one alone (for a profiler)
        let only = std::env::var("ECHOVOX_PROFILE_PAIRS").ok();
        let ways = [("walk", Correspondence::Walk), ("mesh", Correspondence::Mesh)];
        let ways: Vec<_> = ways.into_iter().filter(|(name, _)| only.as_deref().is_none_or(|o| o == *name)).collect();
        let mut passes = vec![Vec::new(); ways.len()];
        for _ in 0..repeats {
            for (k, (_, c)) in ways.iter().enumerate() {
                let mut o = TrackerOptions::default();
                o.icp.correspondence = *c;
                let start = Instant::now();
                timed_track(&model, &frames, &t, &pose0, o);
                passes[k].push(start.elapsed().as_secs_f64() * 1e6 / t.len() as f64);
            }
        }
        for ((name, _), p) in ways.iter().zip(passes) {
            println!("BoneTracker ({name}): least pass {:.1} us per frame, median {:.1}", least(&p), median(p));
        }
        return;
    }
    for warm in [false, true] {
        if only_warm && !warm {
            continue;
        }
        let (mut t, mut passes) = (Vec::new(), Vec::new());
        let each = if warm { 10 } else { 1 };
        for _ in 0..repeats {
            let start = Instant::now();
            for (p, m) in &problems {
                let t0 = Instant::now();
                for _ in 0..each {
                    timed_icp(&model, p, m, &o);
                }
                t.push(t0.elapsed().as_secs_f64() * 1e6 / each as f64);
            }
            passes.push(start.elapsed().as_secs_f64() * 1e6 / (problems.len() * each) as f64);
        }
        println!(
            "icp {}: median {:.1} us per call, least pass {:.1} us",
            if warm { "each problem 10 times" } else { "problems in turn" },
            median(t),
            least(&passes)
        );
    }
}
