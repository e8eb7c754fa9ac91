//! MT-PS-CNN through tract-onnx: load and check a model, preprocess (`rms-v1`,
//! `azimuth-v1`), crop to the mask, tile with a halo, run, paste back.
//!
//! # Layout
//! - [`card`]: the model card and its checks.
//! - [`network`]: the ONNX graph's contract check, the plan cache, running on every core.
//! - [`tiles`]: equal overlapping tiles that join without seams.
//! - this file: [`Cnn`], the [`Solver`].

pub mod card;
pub mod network;
pub mod tiles;

use std::path::{Path, PathBuf};

use ndarray::{Array3, Array4, Axis, s};
use rig_diligent::{NormalMap, Stack};

use self::card::ModelCard;
use self::network::Network;
use super::Solver;
use super::error::{Result, SolveError};
use super::preprocess::{Prepared, rms_normalise};

/// Region sizes are rounded up to a multiple of this (where the frame allows) so that
/// captures of similar objects share plans.
const SIZE_QUANTUM: usize = 16;
/// Smallest automatic tile side.
const MIN_TILE: usize = 32;
/// Largest automatic tile side.
const MAX_TILE: usize = 1024;
/// Bytes of working memory per image, channel and pixel the forward pass needs, a measured
/// multiple of the 4 bytes of one activation (input, output and padding buffers live at
/// once).
const BYTES_PER_ACTIVATION: usize = 4 * 6;
/// Channels assumed when the card does not give the width.
const DEFAULT_WIDTH: usize = 128;

/// The model shipped in the binary: `model/weights/mtpscnn.onnx` and its card, when the
/// checkout had them at build time.
#[cfg(rigd_embedded_model)]
pub const EMBEDDED: Option<(&[u8], &[u8])> = Some((
    include_bytes!(concat!(env!("RIGD_MODEL_DIR"), "/mtpscnn.onnx")),
    include_bytes!(concat!(env!("RIGD_MODEL_DIR"), "/mtpscnn.json")),
));
/// The model shipped in the binary: none in this build.
#[cfg(not(rigd_embedded_model))]
pub const EMBEDDED: Option<(&[u8], &[u8])> = None;

/// How the CNN runs.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CnnOptions {
    /// Threads for tract's matrix products; default: every core.
    pub threads: usize,
    /// Tile side in pixels (input window, halo included); `None` picks one from
    /// `memory_mb`, the number of images and the network's width.
    pub tile: Option<usize>,
    /// Working memory one tile may use, in MiB, when `tile` is `None`.
    pub memory_mb: usize,
}

impl Default for CnnOptions {
    fn default() -> Self {
        CnnOptions {
            threads: std::thread::available_parallelism().map_or(1, |n| n.get()),
            tile: None,
            memory_mb: 1024,
        }
    }
}

/// The MT-PS-CNN solver. Frames may come in any order: it applies the canonical order.
#[derive(Debug)]
pub struct Cnn {
    card: ModelCard,
    network: Network,
    options: CnnOptions,
    source: PathBuf,
}

impl Cnn {
    /// Loads `path` (an `.onnx` file) and the card beside it (`.json`), checking both.
    pub fn load(path: &Path, options: CnnOptions) -> Result<Cnn> {
        let card_path = path.with_extension("json");
        let onnx = std::fs::read(path).map_err(|e| SolveError::io(path, e))?;
        let card = std::fs::read(&card_path).map_err(|e| SolveError::io(&card_path, e))?;
        Self::from_bytes(&onnx, &card, path, options)
    }

    /// The model embedded in the binary, or `None` when this build has none.
    pub fn embedded(options: CnnOptions) -> Option<Result<Cnn>> {
        EMBEDDED.map(|(onnx, card)| Self::from_bytes(onnx, card, Path::new("<embedded>"), options))
    }

    /// A model from memory; `label` names it in errors and logs.
    pub fn from_bytes(onnx: &[u8], card: &[u8], label: &Path, options: CnnOptions) -> Result<Cnn> {
        let card = ModelCard::parse(card, &label.with_extension("json"))?;
        card.check(onnx, label)?;
        let network = Network::load(onnx, label, options.threads)?;
        Ok(Cnn {
            card,
            network,
            options,
            source: label.to_path_buf(),
        })
    }

    /// The model card.
    pub fn card(&self) -> &ModelCard {
        &self.card
    }

    /// Where the model came from (a path, or `<embedded>`).
    pub fn source(&self) -> &Path {
        &self.source
    }

    /// The network (plan cache, threads).
    pub fn network(&self) -> &Network {
        &self.network
    }

    /// The tile side used for `q` images.
    pub fn tile_size(&self, q: usize) -> usize {
        let halo = self.card.receptive_radius;
        let floor = MIN_TILE.max(2 * halo + 8);
        if let Some(t) = self.options.tile {
            return t.max(2 * halo + 1);
        }
        let width = self.card.config.width.unwrap_or(DEFAULT_WIDTH).max(1);
        let per_pixel = q.max(1) * width * BYTES_PER_ACTIVATION;
        let pixels = self.options.memory_mb * (1 << 20) / per_pixel;
        let side = ((pixels as f64).sqrt() as usize / 8) * 8;
        side.clamp(floor, MAX_TILE)
    }

    fn solve_prepared(&self, p: &mut Prepared) -> Result<Array3<f32>> {
        rms_normalise(&mut p.images);
        let (q, _, h, w) = p.images.dim();
        let halo = self.card.receptive_radius;
        let lights = Array3::from_shape_fn((1, q, 3), |(_, k, c)| p.lights[k][c]);
        let mut normals = Array3::<f32>::zeros((h, w, 3));
        let tiles = tiles::tiles(h, w, self.tile_size(q), halo);
        let mut ran = 0;
        for t in &tiles {
            let owned = p.mask.slice(s![t.own_rows.clone(), t.own_cols.clone()]);
            if !owned.iter().any(|&m| m) {
                continue;
            }
            ran += 1;
            let images = p
                .images
                .slice(s![.., .., t.rows.clone(), t.cols.clone()])
                .insert_axis(Axis(0))
                .as_standard_layout()
                .into_owned();
            let mask = p
                .mask
                .slice(s![t.rows.clone(), t.cols.clone()])
                .mapv(|m| if m { 1.0f32 } else { 0.0 })
                .insert_axis(Axis(0))
                .insert_axis(Axis(0));
            let out: Array4<f32> = self.network.run(images, lights.clone(), mask)?;
            for y in t.own_rows.clone() {
                for x in t.own_cols.clone() {
                    for c in 0..3 {
                        normals[[y, x, c]] = out[[0, c, y - t.rows.start, x - t.cols.start]];
                    }
                }
            }
        }
        tracing::debug!(tiles = tiles.len(), ran, q, h, w, "cnn pass");
        Ok(normals)
    }
}

impl Solver for Cnn {
    fn name(&self) -> &str {
        "cnn"
    }

    fn solve(&self, stack: &Stack) -> Result<NormalMap> {
        let mut p = Prepared::new(stack, self.card.receptive_radius, SIZE_QUANTUM)?;
        let crop = self.solve_prepared(&mut p)?;
        Ok(p.uncrop(&crop))
    }
}
