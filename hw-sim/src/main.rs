//! `rig-sim`: renders scenes and writes training data. Parses flags and delegates.

use std::path::PathBuf;

use anyhow::Context;
use clap::{Parser, Subcommand};

use rig_sim::dataset::{self, DatasetConfig, lights::Layout};

#[derive(Parser)]
#[command(
    name = "rig-sim",
    version,
    about = "The simulated photometric-stereo world"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Write training shards for the network (format rig-sim-dataset/1).
    Dataset(DatasetArgs),
}

#[derive(clap::Args)]
struct DatasetArgs {
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
    /// Number of samples.
    #[arg(long, default_value_t = 1000)]
    samples: usize,
    /// Images (lights) per sample.
    #[arg(long, default_value_t = 32)]
    images: usize,
    /// Crop size in pixels.
    #[arg(long, default_value_t = 32)]
    size: usize,
    /// Seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Most samples per shard (at most 1000).
    #[arg(long, default_value_t = 1000)]
    shard_size: usize,
    /// Light layout.
    #[arg(long, value_enum, default_value_t = Layout::Hemisphere)]
    lights: Layout,
    /// Largest polar angle of hemisphere lights, degrees.
    #[arg(long, default_value_t = 70.0)]
    max_polar: f32,
    /// LED-to-LED brightness spread (0.3: +-30 %).
    #[arg(long, default_value_t = 0.3)]
    intensity_spread: f32,
    /// Colour deviation of the lights (0.1: +-10 %).
    #[arg(long, default_value_t = 0.1)]
    tint: f32,
    /// No cast shadows (attached shadows remain).
    #[arg(long)]
    no_shadows: bool,
    /// The ideal noiseless 16-bit sensor for every sample.
    #[arg(long)]
    no_noise: bool,
    /// Largest ambient light as a fraction of the light level.
    #[arg(long, default_value_t = 0.0)]
    ambient: f32,
    /// Least fraction of a crop on the object.
    #[arg(long, default_value_t = 0.3)]
    min_mask: f32,
    /// Weights of the material classes dark,metal,plastic,ceramic,matte.
    #[arg(long, value_delimiter = ',', num_args = 5, default_values_t = [0.25, 0.30, 0.20, 0.10, 0.15])]
    materials: Vec<f32>,
    /// Worker threads (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// Overwrite a dataset already in the folder.
    #[arg(long)]
    force: bool,
}

fn dataset(a: DatasetArgs) -> anyhow::Result<()> {
    let cfg = DatasetConfig {
        samples: a.samples,
        images: a.images,
        size: a.size,
        seed: a.seed,
        shard_size: a.shard_size,
        lights: a.lights,
        max_polar_deg: a.max_polar,
        intensity_spread: a.intensity_spread,
        tint: a.tint,
        shadows: !a.no_shadows,
        noise: !a.no_noise,
        ambient: a.ambient,
        min_mask: a.min_mask,
        material_weights: [
            a.materials[0],
            a.materials[1],
            a.materials[2],
            a.materials[3],
            a.materials[4],
        ],
        ..DatasetConfig::default()
    };
    let mut pool = rayon::ThreadPoolBuilder::new();
    if let Some(n) = a.threads {
        pool = pool.num_threads(n);
    }
    let pool = pool.build().context("thread pool")?;
    let progress = |done: usize, all: usize, s: f64| {
        if done == all || done % 1000 < 64 {
            eprintln!(
                "{done}/{all} samples, {s:.1} s ({:.0} samples/s)",
                done as f64 / s.max(1e-9)
            );
        }
    };
    let t0 = std::time::Instant::now();
    pool.install(|| dataset::generate(&cfg, &a.out, a.force, &progress))?;
    println!(
        "wrote {} samples to {} in {:.1} s on {} threads",
        cfg.samples,
        a.out.display(),
        t0.elapsed().as_secs_f64(),
        pool.current_num_threads()
    );
    Ok(())
}

fn main() -> anyhow::Result<()> {
    match Cli::parse().command {
        Command::Dataset(a) => dataset(a),
    }
}
