//! [`LightTable`]: one unit direction and one RGB intensity per light, in light (LED) order:
//! what a light calibration says, what the simulator knows exactly, and what a capture's
//! stack takes its lights from. The workspace's one light-table type, and its one reader of
//! light files ([`LightTable::read`]).

use std::path::Path;

use crate::folder::names;
use crate::lightfile;
use crate::{Error, Result};

/// Directions toward the lights and their relative RGB intensities, by light number.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LightTable {
    /// Unit direction from the object toward each light.
    pub directions: Vec<[f32; 3]>,
    /// Relative RGB intensity of each light.
    pub intensities: Vec<[f32; 3]>,
}

impl LightTable {
    /// `directions` with equal (unit) intensities.
    pub fn equal(directions: Vec<[f32; 3]>) -> LightTable {
        let intensities = vec![[1.0; 3]; directions.len()];
        LightTable {
            directions,
            intensities,
        }
    }

    /// Reads a light table: a folder with `light_directions.txt` and `light_intensities.txt`
    /// (equal intensities when that file is missing), or one light file, Relight's `.lp` or
    /// else DiLiGenT's `x y z` per line, with equal intensities (a file says only what is in
    /// it: name the folder for its intensities). Directions are normalised; each must point
    /// to the camera's side (z > 0) and each intensity channel be above 0.
    pub fn read(path: &Path) -> Result<LightTable> {
        let (directions, intensities) = if path.is_dir() {
            let d = lightfile::read_triples(&path.join(names::DIRECTIONS))?;
            let ip = path.join(names::INTENSITIES);
            let i = if ip.is_file() {
                Some(lightfile::read_triples(&ip)?)
            } else {
                None
            };
            (d, i)
        } else if path
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("lp"))
        {
            let e = lightfile::read_lp(path)?;
            (e.into_iter().map(|e| e.direction).collect(), None)
        } else {
            (lightfile::read_triples(path)?, None)
        };
        let invalid = |message: String| Error::Invalid {
            path: path.into(),
            message,
        };
        if directions.is_empty() {
            return Err(invalid("no light directions".into()));
        }
        let intensities = intensities.unwrap_or_else(|| vec![[1.0; 3]; directions.len()]);
        if intensities.len() != directions.len() {
            return Err(invalid(format!(
                "{} intensities for {} directions",
                intensities.len(),
                directions.len()
            )));
        }
        let mut unit = Vec::with_capacity(directions.len());
        for (k, d) in directions.iter().enumerate() {
            let n = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
            if !n.is_finite() || n < 1e-6 || d[2] <= 0.0 {
                return Err(invalid(format!(
                    "light {} has direction {d:?}, not one toward the camera's side (z > 0)",
                    k + 1
                )));
            }
            unit.push([d[0] / n, d[1] / n, d[2] / n]);
        }
        if let Some((k, i)) = intensities
            .iter()
            .enumerate()
            .find(|(_, i)| i.iter().any(|v| !v.is_finite() || *v <= 0.0))
        {
            return Err(invalid(format!(
                "light {} has intensity {i:?} (every channel must be above 0)",
                k + 1
            )));
        }
        Ok(LightTable {
            directions: unit,
            intensities,
        })
    }

    /// Lights it has a direction and an intensity for.
    pub fn len(&self) -> usize {
        self.directions.len().min(self.intensities.len())
    }

    /// Whether it has none.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The lights `indices` picks, in that order.
    ///
    /// # Panics
    /// If an index is not below [`LightTable::len`].
    pub fn select(&self, indices: impl IntoIterator<Item = usize>) -> LightTable {
        let (directions, intensities) = indices
            .into_iter()
            .map(|i| (self.directions[i], self.intensities[i]))
            .unzip();
        LightTable {
            directions,
            intensities,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_selection_keeps_each_lights_pair_in_the_order_asked() {
        let t = LightTable {
            directions: vec![[0.0, 0.0, 1.0], [0.6, 0.0, 0.8], [0.0, 0.6, 0.8]],
            intensities: vec![[1.0; 3], [2.0; 3], [3.0; 3]],
        };
        let s = t.select([2, 0]);
        assert_eq!(s.directions, [[0.0, 0.6, 0.8], [0.0, 0.0, 1.0]]);
        assert_eq!(s.intensities, [[3.0; 3], [1.0; 3]]);
        assert_eq!(
            LightTable::equal(vec![[0.0, 0.0, 1.0]]).intensities,
            [[1.0; 3]]
        );
        assert!(LightTable::default().is_empty());
    }

    #[test]
    fn folders_and_light_files_read_and_bad_ones_are_explained() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        lightfile::write_triples(
            &d.join(names::DIRECTIONS),
            &[[0.0, 0.0, 2.0], [0.6, 0.0, 0.8]],
        )
        .unwrap();
        // Equal intensities while the folder has none.
        assert_eq!(LightTable::read(d).unwrap().intensities, [[1.0; 3]; 2]);
        lightfile::write_triples(
            &d.join(names::INTENSITIES),
            &[[1.0, 0.9, 0.8], [1.1, 1.0, 1.0]],
        )
        .unwrap();
        let t = LightTable::read(d).unwrap();
        assert_eq!(t.directions[0], [0.0, 0.0, 1.0]);
        assert_eq!(t.intensities[1], [1.1, 1.0, 1.0]);

        // A bare file says only what is in it, whatever lies beside it.
        let t = LightTable::read(&d.join(names::DIRECTIONS)).unwrap();
        assert_eq!(t.intensities, [[1.0; 3]; 2]);

        // Relight's .lp.
        let lp = d.join("rig.lp");
        std::fs::write(&lp, "2\n001.png 0 0 1\n002.png 0 0.6 0.8\n").unwrap();
        assert!((LightTable::read(&lp).unwrap().directions[1][1] - 0.6).abs() < 1e-6);

        let refused = |name: &str, text: &str| {
            let p = d.join(name);
            std::fs::write(&p, text).unwrap();
            LightTable::read(&p).unwrap_err().to_string()
        };
        let e = refused("behind.txt", "0 0 1\n0 0 -1\n");
        assert!(e.contains("behind.txt") && e.contains("light 2"), "{e}");
        assert!(refused("zero.txt", "0 0 0\n").contains("light 1"));
        assert!(refused("empty.txt", "\n").contains("no light directions"));
        assert!(refused("words.txt", "up\n").contains("words.txt:1"));

        std::fs::write(d.join(names::INTENSITIES), "1 1 1\n").unwrap();
        let e = LightTable::read(d).unwrap_err().to_string();
        assert!(e.contains("1 intensities for 2 directions"), "{e}");
        std::fs::write(d.join(names::INTENSITIES), "1 1 1\n1 0 1\n").unwrap();
        let e = LightTable::read(d).unwrap_err().to_string();
        assert!(e.contains("light 2 has intensity"), "{e}");
    }
}
