//! A calibration folder read back: the light table and the rig model that `rigd serve` drives
//! real LEDs with, from what `rigd calibrate` wrote ([`super::lightfiles`]) or any DiLiGenT or
//! Relight light file.

use std::path::Path;

use anyhow::{Context as _, bail};
use rig_diligent::{LightTable, lightfile};

/// The rig model of a calibration folder (`rig_model.json` with one light per LED, in LED
/// order), if it has one beside the light files.
pub fn load_rig_model(path: &Path, leds: usize) -> anyhow::Result<Option<rig_diligent::RigModel>> {
    let p = path.join(rig_diligent::rig_model::FILE);
    if !path.is_dir() || !p.is_file() {
        return Ok(None);
    }
    let m = rig_diligent::RigModel::read(&p)?;
    if leds > 0 && m.len() != leds {
        bail!(
            "{}: {} lights for a controller with {leds} LEDs (one per LED, in LED order)",
            p.display(),
            m.len()
        );
    }
    Ok(Some(m))
}

/// Reads a light calibration for `leds` LEDs (0: as many as the file has): a folder with
/// `light_directions.txt` and `light_intensities.txt` (equal intensities when that file is
/// missing), or one light file (`.lp`: Relight's; else DiLiGenT's `x y z` per line), one
/// light per LED in LED order. Directions are normalised.
pub fn load_calibration(path: &Path, leds: usize) -> anyhow::Result<LightTable> {
    let ctx = || format!("reading the light calibration {}", path.display());
    let (dirs, ints) = if path.is_dir() {
        let d = lightfile::read_triples(&path.join("light_directions.txt")).with_context(ctx)?;
        let ip = path.join("light_intensities.txt");
        let i = if ip.is_file() {
            Some(lightfile::read_triples(&ip).with_context(ctx)?)
        } else {
            None
        };
        (d, i)
    } else if path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("lp"))
    {
        let e = lightfile::read_lp(path).with_context(ctx)?;
        (e.iter().map(|e| e.direction).collect(), None)
    } else {
        (lightfile::read_triples(path).with_context(ctx)?, None)
    };
    if leds > 0 && dirs.len() != leds {
        bail!(
            "{}: {} light directions for a controller with {leds} LEDs (one per LED, in LED order)",
            path.display(),
            dirs.len()
        );
    }
    let ints = ints.unwrap_or_else(|| vec![[1.0; 3]; dirs.len()]);
    if ints.len() != dirs.len() {
        bail!(
            "{}: {} intensities for {} directions",
            path.display(),
            ints.len(),
            dirs.len()
        );
    }
    let mut out = Vec::with_capacity(dirs.len());
    for (k, d) in dirs.iter().enumerate() {
        let n = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        if !n.is_finite() || n < 1e-6 || d[2] <= 0.0 {
            bail!(
                "{}: light {} has direction {d:?}, not one toward the camera's side (z > 0)",
                path.display(),
                k + 1
            );
        }
        out.push([d[0] / n, d[1] / n, d[2] / n]);
    }
    if let Some((k, i)) = ints
        .iter()
        .enumerate()
        .find(|(_, i)| i.iter().any(|v| !v.is_finite() || *v <= 0.0))
    {
        bail!(
            "{}: light {} has intensity {i:?} (every channel must be above 0)",
            path.display(),
            k + 1
        );
    }
    Ok(LightTable {
        directions: out,
        intensities: ints,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn calibration_folders_and_light_files_load_and_bad_ones_are_explained() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        lightfile::write_triples(
            &d.join("light_directions.txt"),
            &[[0.0, 0.0, 2.0], [0.6, 0.0, 0.8]],
        )
        .unwrap();
        lightfile::write_triples(
            &d.join("light_intensities.txt"),
            &[[1.0, 0.9, 0.8], [1.1, 1.0, 1.0]],
        )
        .unwrap();
        let t = load_calibration(d, 2).unwrap();
        assert_eq!(t.directions[0], [0.0, 0.0, 1.0]);
        assert_eq!(t.intensities[1], [1.1, 1.0, 1.0]);
        let e = load_calibration(d, 16).unwrap_err().to_string();
        assert!(
            e.contains("2 light directions") && e.contains("16 LEDs"),
            "{e}"
        );

        // A bare DiLiGenT file: equal intensities.
        let t = load_calibration(&d.join("light_directions.txt"), 0).unwrap();
        assert_eq!(t.intensities, vec![[1.0; 3]; 2]);

        // Relight's .lp.
        let lp = d.join("rig.lp");
        std::fs::write(&lp, "2\n001.png 0 0 1\n002.png 0 0.6 0.8\n").unwrap();
        let t = load_calibration(&lp, 2).unwrap();
        assert!((t.directions[1][1] - 0.6).abs() < 1e-6);

        // A light behind the object.
        std::fs::write(d.join("bad.txt"), "0 0 1\n0 0 -1\n").unwrap();
        let e = load_calibration(&d.join("bad.txt"), 2)
            .unwrap_err()
            .to_string();
        assert!(e.contains("light 2"), "{e}");
    }
}
