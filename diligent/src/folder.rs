//! Reading and writing a [`Stack`] as a DiLiGenT folder.
//!
//! # Layout
//! ```text
//! filenames.txt           one frame file name per line, in frame order
//! light_directions.txt    x y z per frame (toward the light)
//! light_intensities.txt   r g b per frame
//! mask.png                8-bit, 255 on the object
//! 001.png ...             the frames, 16-bit RGB (8-bit and grey are read too)
//! dark.png                optional (ours): the frame with every light off
//! Normal_gt.npy           optional: float32 H x W x 3 ground truth
//! ```

use std::fs;
use std::path::Path;

use ndarray::{Array2, Array3};

use crate::{Error, NormalMap, Result, Stack, lightfile, npy, png};

/// File names inside a DiLiGenT folder.
pub mod names {
    /// Frame file names, in order.
    pub const FILENAMES: &str = "filenames.txt";
    /// Light directions.
    pub const DIRECTIONS: &str = "light_directions.txt";
    /// Light intensities.
    pub const INTENSITIES: &str = "light_intensities.txt";
    /// Object mask.
    pub const MASK: &str = "mask.png";
    /// Dark (all lights off) frame; our addition.
    pub const DARK: &str = "dark.png";
    /// Ground-truth normals.
    pub const NORMAL_GT: &str = "Normal_gt.npy";
}

/// The frames of a folder without its light files, as calibration input needs them.
#[derive(Clone, Debug)]
pub struct Frames {
    /// Frame file names, in order.
    pub names: Vec<String>,
    /// The frames, H x W x 3 in 0..=1.
    pub frames: Vec<Array3<f32>>,
    /// `mask.png` if the folder has one.
    pub mask: Option<Array2<bool>>,
    /// `dark.png` if the folder has one.
    pub dark: Option<Array3<f32>>,
}

/// Decodes many PNG frames on all cores, keeping their order.
fn read_frames_parallel(dir: &Path, names: &[String]) -> Result<Vec<Array3<f32>>> {
    let threads = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1);
    let chunk = names.len().div_ceil(threads).max(1);
    std::thread::scope(|s| {
        let handles: Vec<_> = names
            .chunks(chunk)
            .map(|part| {
                s.spawn(move || {
                    part.iter()
                        .map(|n| png::read_frame(&dir.join(n)))
                        .collect::<Result<Vec<_>>>()
                })
            })
            .collect();
        let mut out = Vec::with_capacity(names.len());
        for h in handles {
            out.extend(h.join().expect("frame decoder panicked")?);
        }
        Ok(out)
    })
}

/// Reads the frames, mask and dark frame of a folder (`filenames.txt` gives the order).
pub fn read_frames(dir: &Path) -> Result<Frames> {
    let names = lightfile::read_filenames(&dir.join(names::FILENAMES))?;
    if names.is_empty() {
        return Err(Error::Inconsistent(format!(
            "{} lists no frames",
            dir.join(names::FILENAMES).display()
        )));
    }
    let frames = read_frames_parallel(dir, &names)?;
    let mask_path = dir.join(names::MASK);
    let mask = if mask_path.exists() {
        Some(png::read_mask(&mask_path)?)
    } else {
        None
    };
    let dark_path = dir.join(names::DARK);
    let dark = if dark_path.exists() {
        Some(png::read_frame(&dark_path)?)
    } else {
        None
    };
    Ok(Frames {
        names,
        frames,
        mask,
        dark,
    })
}

/// Reads a DiLiGenT folder into a validated [`Stack`].
///
/// A folder without `mask.png` is taken as all object (DiLiGenT's folders always have one);
/// callers that want to tell the two apart use [`read_frames`].
pub fn read_folder(dir: &Path) -> Result<Stack> {
    let f = read_frames(dir)?;
    let lights = lightfile::read_triples(&dir.join(names::DIRECTIONS))?;
    let intensities = lightfile::read_triples(&dir.join(names::INTENSITIES))?;
    let (h, w, _) = f.frames[0].dim();
    let mask = f.mask.unwrap_or_else(|| Array2::from_elem((h, w), true));
    let mut stack = Stack {
        names: f.names,
        frames: f.frames,
        lights,
        intensities,
        mask,
        dark: f.dark,
        rig: read_rig_model(dir)?,
    };
    stack.validate()?;
    Ok(stack)
}

/// Reads `rig_model.json` if the folder has one.
pub fn read_rig_model(dir: &Path) -> Result<Option<crate::RigModel>> {
    let p = dir.join(crate::rig_model::FILE);
    if p.exists() {
        crate::RigModel::read(&p).map(Some)
    } else {
        Ok(None)
    }
}

/// Reads `Normal_gt.npy` if the folder has one.
pub fn read_ground_truth(dir: &Path) -> Result<Option<NormalMap>> {
    let p = dir.join(names::NORMAL_GT);
    if p.exists() {
        npy::read_normals(&p).map(Some)
    } else {
        Ok(None)
    }
}

/// Writes `stack` into `dir` (created if missing) as a DiLiGenT folder, frames as 16-bit PNG.
/// Encoding runs on all cores.
pub fn write_folder(dir: &Path, stack: &Stack) -> Result<()> {
    let mut stack = stack.clone();
    stack.validate()?;
    fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    lightfile::write_filenames(&dir.join(names::FILENAMES), &stack.names)?;
    lightfile::write_triples(&dir.join(names::DIRECTIONS), &stack.lights)?;
    lightfile::write_triples(&dir.join(names::INTENSITIES), &stack.intensities)?;
    png::write_mask(&dir.join(names::MASK), &stack.mask)?;
    if let Some(dark) = &stack.dark {
        png::write_frame16(&dir.join(names::DARK), dark.view())?;
    }
    if let Some(rig) = &stack.rig {
        rig.write(&dir.join(crate::rig_model::FILE))?;
    }
    let threads = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1);
    let jobs: Vec<(&String, &Array3<f32>)> = stack.names.iter().zip(&stack.frames).collect();
    let chunk = jobs.len().div_ceil(threads).max(1);
    std::thread::scope(|s| {
        let handles: Vec<_> = jobs
            .chunks(chunk)
            .map(|part| {
                s.spawn(move || {
                    for (name, frame) in part {
                        png::write_frame16(&dir.join(name), frame.view())?;
                    }
                    Ok::<_, Error>(())
                })
            })
            .collect();
        for h in handles {
            h.join().expect("frame encoder panicked")?;
        }
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Stack {
        let q = 3;
        Stack {
            names: (0..q).map(|k| format!("{:03}.png", k + 1)).collect(),
            frames: (0..q)
                .map(|k| {
                    Array3::from_shape_fn((4, 5, 3), |(y, x, c)| ((k + y + x + c) % 7) as f32 / 7.0)
                })
                .collect(),
            lights: vec![[0.0, 0.0, 1.0], [0.6, 0.0, 0.8], [0.0, -0.6, 0.8]],
            intensities: vec![[1.0, 1.1, 0.9]; q],
            mask: Array2::from_shape_fn((4, 5), |(y, x)| y > 0 && x < 4),
            dark: Some(Array3::from_elem((4, 5, 3), 0.01)),
            rig: None,
        }
    }

    #[test]
    fn folder_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let s = sample();
        write_folder(dir.path(), &s).unwrap();
        let t = read_folder(dir.path()).unwrap();
        assert_eq!(t.names, s.names);
        assert_eq!(t.mask, s.mask);
        for (a, b) in s.lights.iter().zip(&t.lights) {
            for c in 0..3 {
                assert!((a[c] - b[c]).abs() < 1e-5);
            }
        }
        for (a, b) in s.frames.iter().zip(&t.frames) {
            assert!(a.iter().zip(b.iter()).all(|(x, y)| (x - y).abs() < 1e-4));
        }
        assert!(t.dark.is_some());
    }

    #[test]
    fn missing_frame_names_the_file() {
        let dir = tempfile::tempdir().unwrap();
        write_folder(dir.path(), &sample()).unwrap();
        std::fs::remove_file(dir.path().join("002.png")).unwrap();
        let e = read_folder(dir.path()).unwrap_err().to_string();
        assert!(e.contains("002.png"), "{e}");
    }

    #[test]
    fn count_mismatch_is_reported() {
        let dir = tempfile::tempdir().unwrap();
        write_folder(dir.path(), &sample()).unwrap();
        std::fs::write(dir.path().join(names::DIRECTIONS), "0 0 1\n0 0 1\n").unwrap();
        let e = read_folder(dir.path()).unwrap_err().to_string();
        assert!(
            e.contains("3 frames but 3 names, 2 light directions"),
            "{e}"
        );
    }
}
