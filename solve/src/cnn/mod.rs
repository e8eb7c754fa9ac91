//! MT-PS-CNN: load and check a model (tract-onnx), preprocess (`rms-v1`,
//! `azimuth-v1`), crop to the mask, tile with a halo, run, paste back.
//!
//! # Layout
//! - [`card`]: the model card and its checks.
//! - [`evaluate`]: [`Evaluate`], where the network runs (here, or an inference server).
//! - [`flips`]: the eight flips and transpositions that test-time averaging runs.
//! - [`network`]: the ONNX graph's contract check, the plan cache, running on every core.
//! - [`native`]: the native executor of the MT-PS-CNN family (the default where it applies).
//! - [`tiles`]: equal overlapping tiles that join without seams.
//! - this file: [`Cnn`], the [`Solver`].

pub mod card;
pub mod evaluate;
pub mod flips;
pub mod native;
pub mod network;
pub mod tiles;

use std::ops::Range;
use std::path::{Path, PathBuf};

use ndarray::{Array2, Array3, Array4, Array5, ArrayD, Axis, s};
use rig_diligent::{NormalMap, RigModel, Stack};

use self::card::{Contract, ModelCard};
pub use self::evaluate::Evaluate;
use self::flips::Flip;
use self::native::Native;
use self::network::Network;
use super::error::{Result, SolveError};
use super::preprocess::{Prepared, Rect, canonical_order, rms_normalise};
use super::{Solver, nearfield};

/// Region sizes are rounded up to a multiple of this (where the frame allows) so that
/// captures of similar objects share plans.
const SIZE_QUANTUM: usize = 8;
/// Smallest automatic tile side.
const MIN_TILE: usize = 32;
/// Largest automatic tile side.
const MAX_TILE: usize = 1024;
/// Bytes of working memory per image, channel and pixel the forward pass needs: 4 bytes
/// of one activation times the 3 to 3.5 activations that live at once (measured peak
/// resident memory, `bench/README.md`), rounded up.
const BYTES_PER_ACTIVATION: usize = 4 * 4;
/// Bytes per image and pixel of a tile's inputs under the native executor, which holds its
/// features a band at a time: images and lights (6 floats), in the window and its source.
const NATIVE_BYTES_PER_INPUT: usize = 6 * 4 * 2;
/// Channels assumed when the card does not give the width.
const DEFAULT_WIDTH: usize = 128;

/// The model shipped in the binary: `model/weights/mtpscnn.onnx` and its card, when the
/// checkout had them at build time.
#[cfg(rig_solve_embedded_model)]
pub const EMBEDDED: Option<(&[u8], &[u8])> = Some((
    include_bytes!(concat!(env!("RIG_SOLVE_MODEL_DIR"), "/mtpscnn.onnx")),
    include_bytes!(concat!(env!("RIG_SOLVE_MODEL_DIR"), "/mtpscnn.json")),
));
/// The model shipped in the binary: none in this build.
#[cfg(not(rig_solve_embedded_model))]
pub const EMBEDDED: Option<(&[u8], &[u8])> = None;

/// How the CNN runs.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CnnOptions {
    /// Threads for the network (either executor); default: every core.
    pub threads: usize,
    /// Tile side in pixels (input window, halo included); `None` picks one from
    /// `memory_mb`, the number of images and the network's width.
    pub tile: Option<usize>,
    /// Working memory one tile may use, in MiB, when `tile` is `None`.
    pub memory_mb: usize,
    /// Solve more than this many images as interleaved subsets of about this size (in
    /// canonical order) and average the normals, for models trained on fewer images.
    /// `None`: the most images the model was trained on, from its card
    /// ([`ModelCard::trained_images`]; one pass when the card does not say); `Some(0)`: one
    /// pass over all.
    pub subset: Option<usize>,
    /// Average over the eight flips and transpositions of the image (each subset's pass run
    /// eight times, lights and normals turned to match): eight times the work.
    pub flips: bool,
    /// Which executor runs a local model.
    pub executor: CnnExecutor,
}

/// Which executor runs a model in this process.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum CnnExecutor {
    /// The native executor when the graph is the MT-PS-CNN family, tract otherwise.
    #[default]
    Auto,
    /// tract, the reference, for any graph of the contract.
    Tract,
    /// The native executor; loading fails when the graph is not the family.
    Native,
}

impl CnnExecutor {
    /// Parses `auto`, `tract` or `native`.
    pub fn parse(name: &str) -> Option<CnnExecutor> {
        match name {
            "auto" => Some(CnnExecutor::Auto),
            "tract" => Some(CnnExecutor::Tract),
            "native" => Some(CnnExecutor::Native),
            _ => None,
        }
    }
}

impl Default for CnnOptions {
    fn default() -> Self {
        CnnOptions {
            threads: std::thread::available_parallelism().map_or(1, |n| n.get()),
            tile: None,
            memory_mb: 2048,
            subset: None,
            flips: false,
            executor: CnnExecutor::Auto,
        }
    }
}

/// What one CNN pass did.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PassStats {
    /// The region of the frame the network saw (mask bounding box, halo, rounding).
    pub region: Rect,
    /// Input window of every tile (rows, columns): at most the tile side, balanced.
    pub window: (usize, usize),
    /// Tiles the region was cut into.
    pub tiles: usize,
    /// Tiles that ran (the others own no object pixel).
    pub ran: usize,
}

/// The MT-PS-CNN solver. Frames may come in any order: it applies the canonical order.
#[derive(Debug)]
pub struct Cnn {
    card: ModelCard,
    engine: Engine,
    options: CnnOptions,
    source: PathBuf,
}

/// Where a [`Cnn`]'s network runs.
#[derive(Debug)]
enum Engine {
    /// In this process: tract, or the native executor where it runs the graph (boxed: a
    /// network is some hundred bytes).
    Local {
        network: Box<Network>,
        native: Option<Box<Native>>,
    },
    /// Elsewhere ([`Cnn::with_evaluator`]).
    Other(Box<dyn Evaluate>),
}

impl Engine {
    fn evaluator(&self) -> &dyn Evaluate {
        match self {
            Engine::Local {
                native: Some(n), ..
            } => n.as_ref(),
            Engine::Local { network, .. } => network.as_ref(),
            Engine::Other(e) => e.as_ref(),
        }
    }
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
        let version = card.version().expect("checked");
        let network = Network::load(onnx, label, options.threads, version)?;
        let native = match options.executor {
            CnnExecutor::Tract => None,
            choice => match Native::from_onnx(onnx, &card, options.threads)? {
                Ok(n) => Some(Box::new(n)),
                Err(why) if choice == CnnExecutor::Auto => {
                    tracing::info!(model = %label.display(), %why, "tract runs this model");
                    None
                }
                Err(why) => {
                    return Err(SolveError::Contract {
                        path: label.to_path_buf(),
                        message: format!("the native executor cannot run this graph: {why}"),
                    });
                }
            },
        };
        Ok(Cnn {
            card,
            engine: Engine::Local {
                network: Box::new(network),
                native,
            },
            options,
            source: label.to_path_buf(),
        })
    }

    /// The network of `card` run by `evaluator` (an inference server, say): the same
    /// preprocessing, order, tiling and masks as a local model. `label` names the model in
    /// errors and logs. The evaluator must have checked its graph against the card's contract.
    pub fn with_evaluator(
        card: ModelCard,
        evaluator: Box<dyn Evaluate>,
        label: &Path,
        options: CnnOptions,
    ) -> Result<Cnn> {
        let version = card.version().ok_or_else(|| SolveError::Card {
            path: label.with_extension("json"),
            message: format!("unknown contract {:?}", card.contract),
        })?;
        if evaluator.contract() != version {
            return Err(SolveError::Contract {
                path: label.to_path_buf(),
                message: format!(
                    "{} serves a {} graph, the card is {version}",
                    evaluator.describe(),
                    evaluator.contract()
                ),
            });
        }
        Ok(Cnn {
            card,
            engine: Engine::Other(evaluator),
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

    /// The in-process tract network (plan cache, threads); `None` when another evaluator
    /// runs it. The native executor, when it runs the model, leaves its plan cache empty.
    pub fn network(&self) -> Option<&Network> {
        match &self.engine {
            Engine::Local { network, .. } => Some(network.as_ref()),
            Engine::Other(_) => None,
        }
    }

    /// The native executor, when it runs this model.
    pub fn native(&self) -> Option<&Native> {
        match &self.engine {
            Engine::Local {
                native: Some(n), ..
            } => Some(n.as_ref()),
            _ => None,
        }
    }

    /// Where the network runs ([`Evaluate::describe`]).
    pub fn runs_on(&self) -> String {
        self.engine.evaluator().describe()
    }

    /// The largest tile side for `q` images.
    pub fn tile_size(&self, q: usize) -> usize {
        let halo = self.card.receptive_radius;
        let floor = MIN_TILE.max(2 * halo + 8);
        if let Some(t) = self.options.tile {
            return t.max(2 * halo + 1);
        }
        let width = self.card.config.width.unwrap_or(DEFAULT_WIDTH).max(1);
        let per_pixel = match self.native() {
            Some(_) => q.max(1) * NATIVE_BYTES_PER_INPUT,
            None => q.max(1) * width * BYTES_PER_ACTIVATION,
        };
        let pixels = self.options.memory_mb * (1 << 20) / per_pixel;
        let side = ((pixels as f64).sqrt() as usize / 8) * 8;
        side.clamp(floor, MAX_TILE)
    }

    /// The subset size in use ([`CnnOptions::subset`]), `None` for one pass over all.
    pub fn subset(&self) -> Option<usize> {
        match self.options.subset {
            Some(0) => None,
            Some(s) => Some(s),
            None => self.card.trained_images().map(|(_, most)| most),
        }
    }

    /// Number of interleaved subsets `q` images are solved in (1: one pass).
    pub fn parts(&self, q: usize) -> usize {
        match self.subset() {
            Some(s) if q > s => ((q as f64 / s as f64).round() as usize).max(1),
            _ => 1,
        }
    }

    /// The graph contract of the model.
    pub fn contract(&self) -> Contract {
        self.engine.evaluator().contract()
    }

    /// Solves like [`Solver::solve`] and says how the pass went.
    pub fn solve_with_stats(&self, stack: &Stack) -> Result<(NormalMap, PassStats)> {
        self.solve_prepared(stack, None)
    }

    /// Solves with a light direction per pixel, as near LEDs give: `directions[k]` is
    /// H x W x 3, frame `k`'s unit direction toward its light at each pixel (only the mask's
    /// pixels are read); the frames must already be divided by the per-pixel irradiance
    /// ([`nearfield::normalised_stack`]). The canonical order is that of `stack.lights`
    /// (the nominal directions). Needs a `mtpscnn-onnx/2` model.
    pub fn solve_with_directions(
        &self,
        stack: &Stack,
        directions: &[Array3<f32>],
    ) -> Result<(NormalMap, PassStats)> {
        if !self.contract().per_pixel_lights() {
            return Err(SolveError::Contract {
                path: self.source.clone(),
                message: format!(
                    "the model is {}: it takes one light direction per frame, not per pixel",
                    self.contract()
                ),
            });
        }
        let (h, w) = (stack.height(), stack.width());
        if directions.len() != stack.len() || directions.iter().any(|d| d.dim() != (h, w, 3)) {
            return Err(SolveError::Stack(format!(
                "{} per-pixel light maps for {} frames of {h} x {w}: one H x W x 3 map per \
                 frame is needed",
                directions.len(),
                stack.len()
            )));
        }
        self.solve_prepared(stack, Some(directions))
    }

    /// Crops, orders, normalises and runs (in subsets when asked), with per-frame or
    /// per-pixel light directions.
    fn solve_prepared(
        &self,
        stack: &Stack,
        directions: Option<&[Array3<f32>]>,
    ) -> Result<(NormalMap, PassStats)> {
        let mut p = Prepared::new(stack, self.card.receptive_radius, SIZE_QUANTUM)?;
        let q = p.len();
        let parts = self.parts(q);
        // The per-pixel maps over the region, in prepared order: Q x 3 x h x w.
        let maps = directions.map(|d| {
            let r = p.region;
            Array4::from_shape_fn((q, 3, r.height(), r.width()), |(j, c, y, x)| {
                d[p.order[j]][[r.y0 + y, r.x0 + x, c]]
            })
        });
        if parts == 1 && !self.options.flips {
            let mut images = std::mem::replace(&mut p.images, Array4::zeros((0, 0, 0, 0)));
            rms_normalise(&mut images);
            let lights = match maps {
                Some(m) => PassLights::Pixels(m),
                None => PassLights::Frames(p.lights.clone()),
            };
            let (crop, stats) = self.pass(images, &lights, &p.mask, p.region)?;
            return Ok((p.uncrop(&crop), stats));
        }
        // Interleaved subsets of the canonical order (frames j, j + parts, ...), each
        // normalised by itself as `rms-v1` asks, each run under every flip asked for,
        // normals averaged.
        let mut sum = Array3::<f32>::zeros((p.mask.nrows(), p.mask.ncols(), 3));
        let mut stats = None;
        for part in 0..parts {
            let idx: Vec<usize> = (part..q).step_by(parts).collect();
            let mut images = p.images.select(Axis(0), &idx);
            rms_normalise(&mut images);
            let nominal: Vec<[f32; 3]> = idx.iter().map(|&i| p.lights[i]).collect();
            let maps = maps.as_ref().map(|m| m.select(Axis(0), &idx));
            if !self.options.flips {
                // The subset as it is: no copies beyond its own.
                let lights = match maps {
                    Some(m) => PassLights::Pixels(m),
                    None => PassLights::Frames(nominal),
                };
                let (n, s) = self.pass(images, &lights, &p.mask, p.region)?;
                sum += &n;
                stats.get_or_insert(s);
                continue;
            }
            for flip in Flip::ALL {
                let (n, s) = self.flipped_pass(flip, &images, &nominal, maps.as_ref(), &p)?;
                sum += &n;
                // The identity's pass (the first) says how the frame was tiled.
                stats.get_or_insert(s);
            }
        }
        for mut v in sum.lanes_mut(Axis(2)) {
            let len = v.iter().map(|x| x * x).sum::<f32>().sqrt();
            if len > 1e-12 {
                v /= len;
            }
        }
        Ok((p.uncrop(&sum), stats.expect("parts >= 1")))
    }

    /// One pass over normalised `images` (canonical order, `nominal` their directions,
    /// `maps` the per-pixel ones when given) turned by `flip`, its normals turned back. The
    /// flipped lights are put in their own canonical order: a mirror reverses the azimuths.
    fn flipped_pass(
        &self,
        flip: Flip,
        images: &Array4<f32>,
        nominal: &[[f32; 3]],
        maps: Option<&Array4<f32>>,
        p: &Prepared,
    ) -> Result<(Array3<f32>, PassStats)> {
        let turned: Vec<[f32; 3]> = nominal.iter().map(|&l| flip.vector(l)).collect();
        let order = canonical_order(&turned);
        let images = flip.images(images.select(Axis(0), &order).view());
        let lights = match maps {
            Some(m) => {
                let mut m = flip.images(m.select(Axis(0), &order).view());
                // Every pixel's direction (axis 1 of Q x 3 x h x w) turned with the image.
                for mut v in m.lanes_mut(Axis(1)) {
                    let [a, b, c] = flip.vector([v[0], v[1], v[2]]);
                    (v[0], v[1], v[2]) = (a, b, c);
                }
                PassLights::Pixels(m)
            }
            None => PassLights::Frames(order.iter().map(|&i| turned[i]).collect()),
        };
        let mask = flip.mask(p.mask.view());
        let (n, stats) = self.pass(images, &lights, &mask, p.region)?;
        Ok((flip.unflip_normals(n.view()), stats))
    }

    /// One network pass over normalised `images` (Q x 3 x h x w) of `region`, tiled.
    fn pass(
        &self,
        images: Array4<f32>,
        lights: &PassLights,
        mask: &Array2<bool>,
        region: Rect,
    ) -> Result<(Array3<f32>, PassStats)> {
        let (q, _, h, w) = images.dim();
        let halo = self.card.receptive_radius;
        let mut normals = Array3::<f32>::zeros((h, w, 3));
        let tile = self.tile_size(q);
        let window = (
            tiles::balanced(h, tile, halo),
            tiles::balanced(w, tile, halo),
        );
        let tiles = tiles::tiles(h, w, tile, halo);
        let mut ran = 0;
        for t in &tiles {
            let owned = mask.slice(s![t.own_rows.clone(), t.own_cols.clone()]);
            if !owned.iter().any(|&m| m) {
                continue;
            }
            ran += 1;
            if let Some(native) = self.native() {
                // Views, and one direction per frame where that is what there is: no copies.
                let window = images
                    .slice(s![.., .., t.rows.clone(), t.cols.clone()])
                    .insert_axis(Axis(0));
                let window_mask = mask
                    .slice(s![t.rows.clone(), t.cols.clone()])
                    .mapv(|m| if m { 1.0f32 } else { 0.0 })
                    .insert_axis(Axis(0))
                    .insert_axis(Axis(0));
                let frames;
                let tile_lights = match lights {
                    PassLights::Frames(l) => {
                        frames = Array3::from_shape_fn((1, q, 3), |(_, k, c)| l[k][c]).into_dyn();
                        frames.view()
                    }
                    PassLights::Pixels(m) => m
                        .slice(s![.., .., t.rows.clone(), t.cols.clone()])
                        .insert_axis(Axis(0))
                        .into_dyn(),
                };
                let out = native.forward(window, tile_lights, window_mask.view())?;
                paste(&mut normals, &out, t);
                continue;
            }
            let window = images
                .slice(s![.., .., t.rows.clone(), t.cols.clone()])
                .insert_axis(Axis(0))
                .as_standard_layout()
                .into_owned();
            let window_mask = mask
                .slice(s![t.rows.clone(), t.cols.clone()])
                .mapv(|m| if m { 1.0f32 } else { 0.0 })
                .insert_axis(Axis(0))
                .insert_axis(Axis(0));
            let tile_lights = self.tile_lights(lights, q, t.rows.clone(), t.cols.clone());
            let out: Array4<f32> = self
                .engine
                .evaluator()
                .run(window, tile_lights, window_mask)?;
            paste(&mut normals, &out, t);
        }
        tracing::debug!(tiles = tiles.len(), ran, q, h, w, "cnn pass");
        let stats = PassStats {
            region,
            window,
            tiles: tiles.len(),
            ran,
        };
        Ok((normals, stats))
    }

    /// The `lights` input for one tile in the model's contract: per frame (v1), or per pixel
    /// (v2), constant when the directions are per frame.
    fn tile_lights(
        &self,
        lights: &PassLights,
        q: usize,
        rows: Range<usize>,
        cols: Range<usize>,
    ) -> ArrayD<f32> {
        let (th, tw) = (rows.len(), cols.len());
        match (lights, self.contract().per_pixel_lights()) {
            (PassLights::Frames(l), false) => {
                Array3::from_shape_fn((1, q, 3), |(_, k, c)| l[k][c]).into_dyn()
            }
            (PassLights::Frames(l), true) => {
                Array5::from_shape_fn((1, q, 3, th, tw), |(_, k, c, _, _)| l[k][c]).into_dyn()
            }
            (PassLights::Pixels(m), _) => m
                .slice(s![.., .., rows, cols])
                .insert_axis(Axis(0))
                .as_standard_layout()
                .into_owned()
                .into_dyn(),
        }
    }
}

/// Copies the part of a tile's output (1 x 3 x rows x cols) the tile owns into `normals`.
fn paste(normals: &mut Array3<f32>, out: &Array4<f32>, t: &tiles::Tile) {
    for y in t.own_rows.clone() {
        for x in t.own_cols.clone() {
            for c in 0..3 {
                normals[[y, x, c]] = out[[0, c, y - t.rows.start, x - t.cols.start]];
            }
        }
    }
}

/// The light directions of one pass, in prepared (canonical) order.
enum PassLights {
    /// One unit direction per frame.
    Frames(Vec<[f32; 3]>),
    /// A unit direction per pixel of the region, Q x 3 x h x w (contract v2 only).
    Pixels(Array4<f32>),
}

impl Solver for Cnn {
    fn kind(&self) -> crate::SolverKind {
        crate::SolverKind::Cnn
    }

    fn solve(&self, stack: &Stack) -> Result<NormalMap> {
        Ok(self.solve_with_stats(stack)?.0)
    }

    /// A v2 model sees each pixel's own direction toward every LED; a v1 model the
    /// directions from the object's mean point (the trait's default).
    fn solve_near(&self, stack: &Stack, rig: &RigModel, depth: &Array2<f32>) -> Result<NormalMap> {
        let normalised = nearfield::normalised_stack(stack, rig, depth);
        if !self.contract().per_pixel_lights() {
            return self.solve(&normalised);
        }
        let directions = nearfield::light_maps(&normalised.mask, rig, depth);
        Ok(self.solve_with_directions(&normalised, &directions)?.0)
    }
}
