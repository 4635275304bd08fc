//! How often a walk on the surface (`SurfaceModel::pair_walked`, issue 34's first design) ends
//! at the exact closest point, and the two timed: 200,000 points within 0.3-5 mm of the mesh,
//! each paired exactly, then moved by `step` mm in a random direction and paired both ways; the
//! timing over 20,000 such moves (all over the bone: cold caches). From files written by numpy
//! (`tofile`): vertices (f64 n x 3) and faces (u32 m x 3):
//! `cargo run --release -p echovox-benches --example walk_agree -- DIR [step]` (DIR/v.bin,
//! f.bin).
use echovox_benches::{direction, read_mesh, triangle_centre, uniform};
use echovox_core::spatial::band::BandOptions;
use echovox_core::spatial::surface::{Hint, SurfaceModel};

type V = [f64; 3];

/// `from` moved by `s` in a random direction.
fn towards(from: V, s: f64, next: &mut impl FnMut() -> f64) -> V {
    let u = direction(next);
    std::array::from_fn(|k| from[k] + s * u[k])
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let step: f64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(0.13);
    let (v, f) = read_mesh(&args[1]);
    let mut model = SurfaceModel::new(&v, &f).unwrap();
    let cell = model.mean_edge();
    model.set_band(Some(BandOptions { reach: 5.0, cell, memory_limit: 1 << 30, build_after: 0 })).unwrap();
    let mut next = uniform(1);
    // a point `s` mm from a random triangle's centre, and it moved by `step`, with the hint of
    // its exact pair (None when that is beyond 10 mm)
    let mut moves = |n: usize| -> Vec<(V, V, Hint)> {
        let mut out = Vec::new();
        for _ in 0..n {
            let c = triangle_centre(&v, &f, &mut next);
            let s = 0.3 + next() * 4.7;
            let p0 = towards(c, s, &mut next);
            let p1 = towards(p0, step, &mut next);
            let mut h = Hint::default();
            if model.pair_hinted(p0, 10.0, &mut h).is_some() {
                out.push((p0, p1, h));
            }
        }
        out
    };
    let (timed, counted) = (moves(20_000), moves(200_000));
    for round in 0..3 {
        let t0 = std::time::Instant::now();
        for (_, p, h) in &timed {
            std::hint::black_box(model.pair_walked(*p, 10.0, &mut h.clone()));
        }
        let tw = t0.elapsed().as_secs_f64() * 1e9 / timed.len() as f64;
        let t0 = std::time::Instant::now();
        for (_, p, h) in &timed {
            std::hint::black_box(model.pair_hinted(*p, 10.0, &mut h.clone()));
        }
        let te = t0.elapsed().as_secs_f64() * 1e9 / timed.len() as f64;
        println!("round {round}: walk {tw:.0} ns, hinted exact {te:.0} ns a query");
    }
    let (mut same, mut inside, mut worse) = (0, 0, 0.0f64);
    for (_, p1, h) in &counted {
        let walked = model.pair_walked(*p1, 10.0, &mut h.clone());
        let exact = model.pair_hinted(*p1, 10.0, &mut Hint::default());
        match (walked, exact) {
            (Some(w), Some(e)) if w.0 == e.0 => same += 1,
            (w, e) => {
                worse = worse.max(w.map_or(f64::INFINITY, |w| w.2) - e.map_or(0.0, |e| e.2));
                inside += model.closest(*p1, 10.0).is_some_and(|c| c.signed_distance < 0.0) as usize;
            }
        }
    }
    let n = counted.len();
    println!(
        "step {step} mm: {n} queries, walk = exact {same} ({:.3}%), differ {} ({inside} of them inside the bone), \
        worst excess {worse:.4} mm",
        100.0 * same as f64 / n as f64,
        n - same
    );
}
