//! Photometric stereo as a library, with no tokio, HTTP or hardware: surface normals from a
//! stack through MT-PS-CNN (the default; a native executor, tract-onnx for other graphs),
//! Woodham's least squares or a robust least squares behind one [`Solver`] trait;
//! near-field lighting from the rig model (per-pixel light directions and fall-off); depth
//! by normal integration; meshes.
//!
//! ```no_run
//! use rig_solve::{self as solve, LightSelection, SolverKind};
//! let stack = rig_diligent::read_folder("capture".as_ref())?;
//! let solver = solve::build(SolverKind::Cnn, None, &Default::default())?;
//! let normals = solve::reconstruct(solver.as_ref(), &stack, &LightSelection::Spread(16))?;
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! Every solver takes the stack's frames in any order, subtracts the dark frame when there is
//! one, divides by the light intensities, crops to the mask and returns an H x W x 3 map of
//! unit normals (x right, y up, z toward the camera), zero outside the mask.
//!
//! # Layout
//! - [`error`]: the error type, [`SolveError`].
//! - [`selection`]: [`LightSelection`] (`--lights all|16|LIST`), farthest-point spreading.
//! - [`preprocess`]: canonical order `azimuth-v1`, cropping, `rms-v1`.
//! - [`classical`]: least squares and robust least squares.
//! - [`cnn`]: the network: model card, contract check, the native executor and tract, tiling.
//! - [`nearfield`]: per-pixel lighting from the rig model and the normals-depth alternation
//!   ([`nearfield::reconstruct`]).
//! - [`integrate`]: depth from normals (orthographic and pinhole; faer's sparse Cholesky).
//! - [`mesh`]: triangle meshes from depth, binary PLY.
//! - [`inspect`]: albedo, gradient, curvature, detrended height, defects, relighting.
//! - [`rti`]: relightable images (PTM, HSH) in Relight's web layout.

pub mod classical;
pub mod cnn;
pub mod error;
pub mod inspect;
pub mod integrate;
pub mod mesh;
pub mod nearfield;
pub mod preprocess;
pub mod rti;
pub mod selection;
#[cfg(test)]
mod test_scenes;

use std::fmt;
use std::path::Path;
use std::str::FromStr;
use std::sync::Arc;

use ndarray::Array2;
use rig_diligent::{NormalMap, RigModel, Stack};

pub use self::classical::Classical;
pub use self::cnn::{Cnn, CnnExecutor, CnnOptions};
pub use self::error::{Result, SolveError};
pub use self::mesh::Mesh;
pub use self::nearfield::{Lighting, Reconstruction};
pub use self::selection::LightSelection;

/// A photometric-stereo solver. Shared between threads (an HTTP layer holds
/// `Arc<dyn Solver>`); `solve` takes `&self`.
pub trait Solver: Send + Sync {
    /// Which solver it is; its [`Display`](fmt::Display) is the name `--solver`, requests
    /// and `meta.json` use (`cnn`, `ls`, `robust`).
    fn kind(&self) -> SolverKind;

    /// Unit normals of `stack` (H x W x 3, zero outside the mask). Frames may come in any
    /// order; lights must be unit vectors (as [`Stack::validate`] leaves them).
    fn solve(&self, stack: &Stack) -> Result<NormalMap>;

    /// Unit normals of `stack` under the near lights of `rig`, each pixel lit from its
    /// surface point at `depth` (millimetres along the camera axis, H x W). The default
    /// divides the frames by the per-pixel irradiance and solves them with the directions
    /// seen from the object's mean point ([`nearfield::normalised_stack`]); solvers that
    /// can take per-pixel directions override it.
    fn solve_near(&self, stack: &Stack, rig: &RigModel, depth: &Array2<f32>) -> Result<NormalMap> {
        self.solve(&nearfield::normalised_stack(stack, rig, depth))
    }
}

/// The solvers `--solver`, a capture request and `meta.json` name. Serialised as its name.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum SolverKind {
    /// MT-PS-CNN (the default).
    #[default]
    Cnn,
    /// Woodham's least squares.
    Ls,
    /// Least squares without shadowed and specular observations.
    Robust,
}

impl FromStr for SolverKind {
    type Err = SolveError;

    fn from_str(s: &str) -> Result<Self> {
        match s.trim().to_ascii_lowercase().as_str() {
            "cnn" => Ok(SolverKind::Cnn),
            "ls" => Ok(SolverKind::Ls),
            "robust" => Ok(SolverKind::Robust),
            _ => Err(SolveError::UnknownSolver(s.to_string())),
        }
    }
}

impl SolverKind {
    /// Every solver, in the order `rigd --help` lists them.
    pub const ALL: [SolverKind; 3] = [SolverKind::Cnn, SolverKind::Ls, SolverKind::Robust];

    /// Its name: `cnn`, `ls` or `robust`.
    pub fn as_str(self) -> &'static str {
        match self {
            SolverKind::Cnn => "cnn",
            SolverKind::Ls => "ls",
            SolverKind::Robust => "robust",
        }
    }
}

impl fmt::Display for SolverKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl serde::Serialize for SolverKind {
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        s.serialize_str(self.as_str())
    }
}

/// From its name, as [`FromStr`] reads it: an unknown name's error lists the known ones.
impl<'de> serde::Deserialize<'de> for SolverKind {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        let name = <std::borrow::Cow<'de, str>>::deserialize(d)?;
        name.parse().map_err(serde::de::Error::custom)
    }
}

/// Builds a solver. For [`SolverKind::Cnn`], `model` is an `.onnx` file with its card
/// beside it; without one the model embedded in the binary is used, and when the binary
/// has none the solver falls back to least squares with a warning. A model that fails its
/// checks is an error, never a silent fallback.
pub fn build(
    kind: SolverKind,
    model: Option<&Path>,
    options: &CnnOptions,
) -> Result<Arc<dyn Solver>> {
    build_with(kind, model, cnn::EMBEDDED, options)
}

/// The network: `model` (an `.onnx` file with its card beside it), else the one embedded
/// in the binary; `None` when this build has none. The one loader behind [`build`] (and so
/// `rigd reconstruct`) and `rigd serve`'s solvers, so that both run the same model with the
/// same defaults ([`CnnOptions::subset`] from the card among them).
pub fn load_cnn(model: Option<&Path>, options: &CnnOptions) -> Result<Option<Cnn>> {
    load_cnn_with(model, cnn::EMBEDDED, options)
}

fn load_cnn_with(
    model: Option<&Path>,
    embedded: Option<(&[u8], &[u8])>,
    options: &CnnOptions,
) -> Result<Option<Cnn>> {
    match model {
        Some(path) => Cnn::load(path, options.clone()).map(Some),
        None => embedded
            .map(|(onnx, card)| {
                Cnn::from_bytes(onnx, card, Path::new("<embedded>"), options.clone())
            })
            .transpose(),
    }
}

/// [`build`] with `embedded` standing for the model built into the binary.
fn build_with(
    kind: SolverKind,
    model: Option<&Path>,
    embedded: Option<(&[u8], &[u8])>,
    options: &CnnOptions,
) -> Result<Arc<dyn Solver>> {
    if kind != SolverKind::Cnn && model.is_some() {
        tracing::warn!("--model is only used by the cnn solver; {kind} ignores it");
    }
    Ok(match kind {
        SolverKind::Ls => Arc::new(Classical::least_squares()),
        SolverKind::Robust => Arc::new(Classical::robust()),
        SolverKind::Cnn => match load_cnn_with(model, embedded, options)? {
            Some(cnn) => {
                if cnn.card().is_untrained() {
                    tracing::warn!(
                        model = %cnn.source().display(),
                        "the model card says these weights are untrained"
                    );
                }
                Arc::new(cnn)
            }
            None => {
                tracing::warn!(
                    "this build has no embedded model and none was given: \
                         falling back to least squares"
                );
                Arc::new(Classical::least_squares())
            }
        },
    })
}

/// Solves `stack` with the lights `lights` picks out of it.
pub fn reconstruct(
    solver: &dyn Solver,
    stack: &Stack,
    lights: &LightSelection,
) -> Result<NormalMap> {
    solver.solve(&lights.apply(stack)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kinds_parse_and_print() {
        for k in [SolverKind::Cnn, SolverKind::Ls, SolverKind::Robust] {
            assert_eq!(k.to_string().parse::<SolverKind>().unwrap(), k);
        }
        let e = "magic".parse::<SolverKind>().unwrap_err().to_string();
        assert!(e.contains("magic") && e.contains("robust"), "{e}");
    }

    #[test]
    fn a_solver_kind_is_its_name_in_json() {
        for k in SolverKind::ALL {
            let json = serde_json::to_string(&k).unwrap();
            assert_eq!(json, format!("\"{k}\""));
            assert_eq!(serde_json::from_str::<SolverKind>(&json).unwrap(), k);
        }
        let e = serde_json::from_str::<SolverKind>("\"magic\"").unwrap_err();
        assert!(e.to_string().contains("unknown solver \"magic\""), "{e}");
    }

    #[test]
    fn cnn_falls_back_to_least_squares_only_without_a_model() {
        let o = CnnOptions::default();
        assert_eq!(
            build_with(SolverKind::Cnn, None, None, &o).unwrap().kind(),
            SolverKind::Ls
        );
        assert_eq!(
            build_with(SolverKind::Robust, None, None, &o)
                .unwrap()
                .kind(),
            SolverKind::Robust
        );
        // A broken embedded model is an error, not a fallback.
        let broken = Some((&b"not onnx"[..], &b"{}"[..]));
        assert!(build_with(SolverKind::Cnn, None, broken, &o).is_err());
        // So is a model path that does not exist.
        let missing = Path::new("/nonexistent/m.onnx");
        assert!(build_with(SolverKind::Cnn, Some(missing), None, &o).is_err());
        if let Some(shipped) = cnn::EMBEDDED {
            let s = build_with(SolverKind::Cnn, None, Some(shipped), &o).unwrap();
            assert_eq!(s.kind(), SolverKind::Cnn);
        }
    }
}
