//! [`Stack`]: q frames of one scene under q known lights, and its mask.

use ndarray::{Array2, Array3};

use crate::{Error, Result};

/// A normal map: H x W x 3, float32, unit vectors in the workspace frame (x right, y up,
/// z toward the camera), zero outside the mask.
pub type NormalMap = Array3<f32>;

/// One photometric-stereo stack in memory.
///
/// Frames are linear, H x W x 3 (RGB; monochrome frames are replicated into the three channels),
/// scaled so that the sensor's full scale is 1.0 (a 16-bit PNG divided by 65535).
/// `lights[k]` is the unit direction from the surface toward the light of frame `k`;
/// `intensities[k]` that light's relative RGB intensity.
#[derive(Clone, Debug, PartialEq)]
pub struct Stack {
    /// File name of each frame inside its folder (`001.png`, ...).
    pub names: Vec<String>,
    /// The frames, H x W x 3.
    pub frames: Vec<Array3<f32>>,
    /// Unit light direction of each frame (surface toward light).
    pub lights: Vec<[f32; 3]>,
    /// Relative RGB intensity of each frame's light.
    pub intensities: Vec<[f32; 3]>,
    /// Object mask, H x W; `true` on the object.
    pub mask: Array2<bool>,
    /// A frame with every light off (ambient light and black level), if one was taken.
    pub dark: Option<Array3<f32>>,
    /// Where each frame's light sits and how the camera sees (`rig_model.json`); `None`:
    /// distant lights, as `lights` and `intensities` say.
    pub rig: Option<crate::RigModel>,
}

impl Stack {
    /// Number of frames.
    pub fn len(&self) -> usize {
        self.frames.len()
    }

    /// Whether the stack has no frames.
    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    /// Image height in pixels.
    pub fn height(&self) -> usize {
        self.mask.nrows()
    }

    /// Image width in pixels.
    pub fn width(&self) -> usize {
        self.mask.ncols()
    }

    /// Number of object pixels.
    pub fn mask_pixels(&self) -> usize {
        self.mask.iter().filter(|&&m| m).count()
    }

    /// Checks that counts and sizes agree and that the lights are usable: every frame is
    /// H x W x 3 like the mask, one direction and one intensity per frame, directions finite
    /// and non-zero (they are normalised here), intensities finite and positive.
    pub fn validate(&mut self) -> Result<()> {
        let q = self.frames.len();
        if q == 0 {
            return Err(Error::Inconsistent("the stack has no frames".into()));
        }
        if self.names.len() != q || self.lights.len() != q || self.intensities.len() != q {
            return Err(Error::Inconsistent(format!(
                "{q} frames but {} names, {} light directions and {} intensities",
                self.names.len(),
                self.lights.len(),
                self.intensities.len()
            )));
        }
        let shape = [self.height(), self.width(), 3];
        for (name, frame) in self.names.iter().zip(&self.frames) {
            if frame.shape() != shape {
                return Err(Error::Inconsistent(format!(
                    "frame {name} is {:?}, the mask is {}x{}",
                    frame.shape(),
                    shape[0],
                    shape[1]
                )));
            }
        }
        if let Some(dark) = &self.dark
            && dark.shape() != shape
        {
            return Err(Error::Inconsistent(format!(
                "the dark frame is {:?}, the mask is {}x{}",
                dark.shape(),
                shape[0],
                shape[1]
            )));
        }
        for (k, l) in self.lights.iter_mut().enumerate() {
            let n = (l[0] * l[0] + l[1] * l[1] + l[2] * l[2]).sqrt();
            if !n.is_finite() || n < 1e-6 {
                return Err(Error::Inconsistent(format!(
                    "light direction {} ({:?}) is not a direction",
                    k + 1,
                    l
                )));
            }
            *l = [l[0] / n, l[1] / n, l[2] / n];
        }
        let (h, w) = (self.height(), self.width());
        if let Some(rig) = &mut self.rig {
            rig.validate(q, h, w)?;
        }
        for (k, e) in self.intensities.iter().enumerate() {
            if e.iter().any(|v| !v.is_finite() || *v <= 0.0) {
                return Err(Error::Inconsistent(format!(
                    "light intensity {} ({:?}) must be finite and positive",
                    k + 1,
                    e
                )));
            }
        }
        Ok(())
    }

    /// A stack of the frames `indices` (in that order), sharing mask and dark frame.
    ///
    /// # Panics
    /// If an index is out of range.
    pub fn select(&self, indices: &[usize]) -> Stack {
        Stack {
            names: indices.iter().map(|&i| self.names[i].clone()).collect(),
            frames: indices.iter().map(|&i| self.frames[i].clone()).collect(),
            lights: indices.iter().map(|&i| self.lights[i]).collect(),
            intensities: indices.iter().map(|&i| self.intensities[i]).collect(),
            mask: self.mask.clone(),
            dark: self.dark.clone(),
            rig: self.rig.as_ref().map(|r| r.select(indices)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tiny(q: usize) -> Stack {
        Stack {
            names: (0..q).map(|k| format!("{:03}.png", k + 1)).collect(),
            frames: vec![Array3::zeros((2, 3, 3)); q],
            lights: vec![[0.0, 0.0, 2.0]; q],
            intensities: vec![[1.0; 3]; q],
            mask: Array2::from_elem((2, 3), true),
            dark: None,
            rig: None,
        }
    }

    #[test]
    fn validate_normalises_lights() {
        let mut s = tiny(2);
        s.validate().unwrap();
        assert_eq!(s.lights[0], [0.0, 0.0, 1.0]);
    }

    #[test]
    fn validate_names_the_problem() {
        let mut s = tiny(2);
        s.frames[1] = Array3::zeros((3, 3, 3));
        let e = s.validate().unwrap_err().to_string();
        assert!(e.contains("002.png"), "{e}");

        let mut s = tiny(2);
        s.lights[1] = [0.0; 3];
        assert!(
            s.validate()
                .unwrap_err()
                .to_string()
                .contains("light direction 2")
        );

        let mut s = tiny(2);
        s.intensities[0] = [1.0, -1.0, 1.0];
        assert!(
            s.validate()
                .unwrap_err()
                .to_string()
                .contains("intensity 1")
        );

        let mut s = tiny(2);
        s.lights.pop();
        assert!(s.validate().is_err());
    }

    #[test]
    fn select_keeps_order() {
        let s = tiny(4);
        let t = s.select(&[3, 1]);
        assert_eq!(t.names, vec!["004.png", "002.png"]);
        assert_eq!(t.len(), 2);
    }
}
