//! Inference time and peak memory of the network, for `bench/run.sh`.
//!
//! `cargo bench -p rig-solve --bench infer -- --q 16 --size 128 --threads 2 [--runs 5]
//! [--model PATH] [--solver] [--executor native|tract]` prints one JSON line. Without
//! `--solver` it times the bare network on random inputs with a full mask (for tract one
//! plan for 1 x Q x 3 x S x S), as ONNX Runtime gets it in `bench/ort_bench.py`;
//! with `--solver` it times the whole CNN solver on a synthetic sphere filling the S x S
//! region (preprocessing, tiling, pasting). Run one configuration per process, so that the
//! peak resident memory (`VmHWM`) is that configuration's.

use std::path::PathBuf;
use std::time::Instant;

use clap::Parser;
use ndarray::{Array2, Array3, Array4, Array5, ArrayD};
use rig_diligent::Stack;
use rig_solve::cnn::Evaluate;
use rig_solve::{Cnn, CnnExecutor, CnnOptions, Solver};

#[derive(Parser)]
struct Args {
    /// Images.
    #[arg(long)]
    q: usize,
    /// Side of the square object region.
    #[arg(long)]
    size: usize,
    /// Threads for the matrix products.
    #[arg(long)]
    threads: usize,
    /// Timed runs after one warm-up.
    #[arg(long, default_value_t = 5)]
    runs: usize,
    /// ONNX model with its card beside it; default: the embedded one.
    #[arg(long)]
    model: Option<PathBuf>,
    /// Time the whole solver instead of the bare network.
    #[arg(long)]
    solver: bool,
    /// `native` (the MT-PS-CNN executor) or `tract` (the reference).
    #[arg(long, default_value = "native")]
    executor: String,
    /// `cargo bench` passes this; ignored.
    #[arg(long)]
    bench: bool,
}

/// A deterministic pseudo-random stream in 0..1 (splitmix64), so inputs are reproducible.
fn uniform(seed: &mut u64) -> f32 {
    *seed = seed.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *seed;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    ((z ^ (z >> 31)) >> 40) as f32 / (1u64 << 24) as f32
}

fn lights(q: usize, seed: &mut u64) -> Vec<[f32; 3]> {
    (0..q)
        .map(|_| {
            let a = uniform(seed) * std::f32::consts::TAU;
            let z = 0.5 + 0.5 * uniform(seed);
            let r = (1.0 - z * z).sqrt();
            [r * a.cos(), r * a.sin(), z]
        })
        .collect()
}

fn peak_rss_mb() -> f64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<f64>().ok())
        .map_or(f64::NAN, |kb| kb / 1024.0)
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

fn main() {
    let args = Args::parse();
    let executor = match args.executor.as_str() {
        "native" => CnnExecutor::Native,
        "tract" => CnnExecutor::Tract,
        other => panic!("--executor is native or tract, not {other}"),
    };
    let options = CnnOptions {
        threads: args.threads,
        executor,
        ..CnnOptions::default()
    };
    let cnn = match &args.model {
        Some(p) => Cnn::load(p, options),
        None => Cnn::embedded(options).expect("this build has no embedded model"),
    }
    .unwrap_or_else(|e| panic!("{e}"));
    let (q, s) = (args.q, args.size);
    let mut seed = 42u64;
    let ls = lights(q, &mut seed);
    let mut times = Vec::new();
    // The first call optimises the plan; it is reported apart and not timed with the rest.
    let mut first_s = 0.0;
    if args.solver {
        // A sphere inscribed in the region, Lambertian shading.
        let r = s as f32 / 2.0;
        let mask = Array2::from_shape_fn((s, s), |(y, x)| {
            let (dx, dy) = (x as f32 + 0.5 - r, y as f32 + 0.5 - r);
            dx * dx + dy * dy < r * r
        });
        let frames = ls
            .iter()
            .map(|l| {
                Array3::from_shape_fn((s, s, 3), |(y, x, _)| {
                    let (nx, ny) = ((x as f32 + 0.5 - r) / r, (r - y as f32 - 0.5) / r);
                    let nz = (1.0 - nx * nx - ny * ny).max(0.0).sqrt();
                    (0.8 * (nx * l[0] + ny * l[1] + nz * l[2])).max(0.0)
                })
            })
            .collect();
        let stack = Stack {
            names: (0..q).map(|k| format!("{k:03}.png")).collect(),
            frames,
            lights: ls,
            intensities: vec![[1.0; 3]; q],
            mask,
            dark: None,
            rig: None,
        };
        for i in 0..=args.runs {
            let t = Instant::now();
            cnn.solve(&stack).unwrap();
            if i > 0 {
                times.push(t.elapsed().as_secs_f64());
            } else {
                first_s = t.elapsed().as_secs_f64();
            }
        }
    } else {
        let images = Array5::from_shape_fn((1, q, 3, s, s), |_| uniform(&mut seed));
        // One direction per frame (v1), or the same as a constant per-pixel map (v2).
        let shape = cnn.network().expect("local").lights_shape(q, s, s);
        let lights = ArrayD::from_shape_fn(shape, |i| ls[i[1]][i[2]]);
        let mask = Array4::from_elem((1, 1, s, s), 1.0f32);
        let network: &dyn Evaluate = match cnn.native() {
            Some(n) => n,
            None => cnn.network().expect("local"),
        };
        for i in 0..=args.runs {
            let t = Instant::now();
            network
                .run(images.clone(), lights.clone(), mask.clone())
                .unwrap();
            if i > 0 {
                times.push(t.elapsed().as_secs_f64());
            } else {
                first_s = t.elapsed().as_secs_f64();
            }
        }
    }
    println!(
        "{{\"runtime\": \"{}\", \"q\": {q}, \"size\": {s}, \"threads\": {}, \"runs\": {}, \
         \"median_s\": {:.4}, \"min_s\": {:.4}, \"first_s\": {:.4}, \"peak_rss_mb\": {:.1}, \
         \"tile\": {}}}",
        if args.solver {
            format!("{}-solver", args.executor)
        } else {
            args.executor.clone()
        },
        args.threads,
        args.runs,
        median(times.clone()),
        times.iter().copied().fold(f64::MAX, f64::min),
        first_s,
        peak_rss_mb(),
        cnn.tile_size(q),
    );
}
