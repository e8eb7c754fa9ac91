//! The inspection files of a capture folder, their names and what each holds: one list
//! for `rigd reconstruct --inspect`, the daemon's store and `meta.json`.

use std::path::Path;

use ndarray::Array2;
use rig_diligent::{npy, png};

use super::{Inspection, views};
use crate::error::{Result, SolveError};

/// `albedo.npy`: float32 H x W x 3.
pub const ALBEDO_NPY: &str = "albedo.npy";
/// `albedo.png`: its 8-bit view.
pub const ALBEDO_PNG: &str = "albedo.png";
/// `gradient.npy`: float32 H x W x 2.
pub const GRADIENT_NPY: &str = "gradient.npy";
/// `curvature.npy`: float32 H x W x 2.
pub const CURVATURE_NPY: &str = "curvature.npy";
/// `curvature.png`: the mean curvature's view.
pub const CURVATURE_PNG: &str = "curvature.png";
/// `relief.npy`: float32 H x W detrended height.
pub const RELIEF_NPY: &str = "relief.npy";
/// `defects.npy`: float32 H x W score.
pub const DEFECTS_NPY: &str = "defects.npy";
/// `defects.png`: the relief with the defects in red.
pub const DEFECTS_PNG: &str = "defects.png";
/// `defects.json`: the defect list.
pub const DEFECTS_JSON: &str = "defects.json";

/// Every inspection file with what it holds (for `meta.json`); units: see
/// [`super::Summary`].
pub const FILES: &[(&str, &str)] = &[
    (
        ALBEDO_NPY,
        "RGB albedo, float32 H x W x 3, frame units over light intensity",
    ),
    (
        ALBEDO_PNG,
        "albedo view, 8-bit sRGB, the 99th percentile white",
    ),
    (
        GRADIENT_NPY,
        "surface gradient p = -nx/nz, q = -ny/nz (x right, y up), float32 H x W x 2",
    ),
    (
        CURVATURE_NPY,
        "mean and Gaussian curvature, 1/length_unit and 1/length_unit^2, bumps positive, \
         float32 H x W x 2",
    ),
    (
        CURVATURE_PNG,
        "mean curvature view: red convex, blue concave",
    ),
    (
        RELIEF_NPY,
        "height toward the camera minus its low-pass, length_unit, dents negative, float32 H x W",
    ),
    (
        DEFECTS_NPY,
        "defect score |relief| / relief_spread, float32 H x W, 0 on the rim",
    ),
    (
        DEFECTS_PNG,
        "relief in grey (-/+ 4 spreads), defects in red",
    ),
    (
        DEFECTS_JSON,
        "the defects: kind, area, centroid and bounding box (column, row), peak height, score",
    ),
];

/// The `defects.json` document.
#[derive(serde::Serialize)]
struct DefectsDoc<'a> {
    summary: &'a super::Summary,
    defects: &'a [super::Defect],
}

impl Inspection {
    /// Writes every file of [`FILES`] into `dir` (which must exist) and returns their
    /// names. Files are written in place: write into a temporary folder to publish
    /// atomically.
    pub fn write_to(&self, dir: &Path, mask: &Array2<bool>) -> Result<Vec<&'static str>> {
        let (h, w) = mask.dim();
        npy::write_channels(&dir.join(ALBEDO_NPY), &self.albedo)?;
        png::write_rgb8(
            &dir.join(ALBEDO_PNG),
            w,
            h,
            &views::linear_rgb(&self.albedo, mask, None),
        )?;
        npy::write_channels(&dir.join(GRADIENT_NPY), &self.gradient)?;
        npy::write_channels(&dir.join(CURVATURE_NPY), &self.curvature)?;
        let mean = self.curvature.index_axis(ndarray::Axis(2), 0).to_owned();
        png::write_rgb8(&dir.join(CURVATURE_PNG), w, h, &views::signed(&mean, mask))?;
        npy::write_map(&dir.join(RELIEF_NPY), &self.relief)?;
        npy::write_map(&dir.join(DEFECTS_NPY), &self.defects.score)?;
        png::write_rgb8(
            &dir.join(DEFECTS_PNG),
            w,
            h,
            &views::defects(
                &self.relief,
                self.defects.spread,
                &self.defects.defective,
                mask,
            ),
        )?;
        let doc = DefectsDoc {
            summary: &self.summary,
            defects: &self.defects.defects,
        };
        let json = serde_json::to_vec_pretty(&doc)
            .map_err(|e| SolveError::Stack(format!("defects.json: {e}")))?;
        let p = dir.join(DEFECTS_JSON);
        std::fs::write(&p, json).map_err(|e| SolveError::Io {
            path: p.clone(),
            source: e,
        })?;
        Ok(FILES.iter().map(|(n, _)| *n).collect())
    }
}
