//! Where a dataset sample's time goes. Single-threaded; run under `time` for CPU seconds on
//! a shared machine:
//! `cargo run --release --example dataset_speed -- [full|no-shadows|ideal-sensor|sensor] [N]`.

use std::time::Instant;

use rig_sim::dataset::{DatasetConfig, sample};
use rig_sim::render::Sensor;
use rig_sim::render::rng::Rng;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let what = args.get(1).map_or("full", String::as_str);
    let n: u64 = args.get(2).and_then(|a| a.parse().ok()).unwrap_or(300);
    let cfg = DatasetConfig::default();
    let cfg = match what {
        "no-shadows" => DatasetConfig {
            shadows: false,
            ..cfg
        },
        "ideal-sensor" => DatasetConfig {
            noise: false,
            ..cfg
        },
        _ => cfg,
    };
    let t = Instant::now();
    if what == "sensor" {
        // 32 noisy 32 x 32 exposures per "sample".
        let s = Sensor::preset("mv12").expect("preset");
        let irr = vec![0.3f32; 32 * 32 * 3];
        let mut out = vec![0.0f32; irr.len()];
        let mut rng = Rng::new(1);
        for _ in 0..n * 32 {
            s.expose_into(&irr, 0.01, &mut rng, &mut out);
        }
        std::hint::black_box(out);
    } else {
        for i in 0..n {
            std::hint::black_box(sample::make(&cfg, i));
        }
    }
    println!(
        "{what}: {:.2} ms per sample (wall)",
        t.elapsed().as_secs_f64() * 1e3 / n as f64
    );
}
