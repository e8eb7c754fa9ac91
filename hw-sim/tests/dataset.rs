//! `rig-sim dataset` against the contract (model/CONTRACT.md, "Training data").

use std::fs;
use std::path::Path;

use rig_sim::dataset::{self, DatasetConfig, DatasetError};

/// A parsed `.npy`: dtype descriptor, shape, raw little-endian data.
fn read_npy(path: &Path) -> (String, Vec<usize>, Vec<u8>) {
    let bytes = fs::read(path).unwrap();
    assert_eq!(&bytes[..8], b"\x93NUMPY\x01\x00", "{}", path.display());
    let hlen = u16::from_le_bytes([bytes[8], bytes[9]]) as usize;
    assert_eq!((10 + hlen) % 64, 0, "data aligned");
    let header = std::str::from_utf8(&bytes[10..10 + hlen]).unwrap();
    assert!(header.contains("'fortran_order': False"));
    let descr = header
        .split("'descr': '")
        .nth(1)
        .unwrap()
        .split('\'')
        .next()
        .unwrap()
        .to_string();
    let shape_text = header
        .split("'shape': (")
        .nth(1)
        .unwrap()
        .split(')')
        .next()
        .unwrap();
    let shape: Vec<usize> = shape_text
        .split(',')
        .filter(|s| !s.trim().is_empty())
        .map(|s| s.trim().parse().unwrap())
        .collect();
    (descr, shape, bytes[10 + hlen..].to_vec())
}

fn f32s(b: &[u8]) -> Vec<f32> {
    b.chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect()
}

fn f16s(b: &[u8]) -> Vec<f32> {
    b.chunks_exact(2)
        .map(|c| half::f16::from_le_bytes([c[0], c[1]]).to_f32())
        .collect()
}

fn small(samples: usize) -> DatasetConfig {
    DatasetConfig {
        samples,
        images: 8,
        size: 16,
        shard_size: 10,
        seed: 42,
        ..DatasetConfig::default()
    }
}

fn quiet(_: usize, _: usize, _: f64) {}

#[test]
fn files_follow_the_contract() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = small(23);
    dataset::generate(&cfg, dir.path(), false, &quiet).unwrap();
    let index: serde_json::Value =
        serde_json::from_slice(&fs::read(dir.path().join("dataset.json")).unwrap()).unwrap();
    assert_eq!(index["format"], "rig-sim-dataset/1");
    assert_eq!(index["samples"], 23);
    assert_eq!(index["images"], 8);
    assert_eq!(index["size"], 16);
    assert_eq!(index["seed"], 42);
    let shards = index["shards"].as_array().unwrap();
    assert_eq!(
        shards
            .iter()
            .map(|s| s["samples"].as_u64().unwrap())
            .collect::<Vec<_>>(),
        vec![10, 10, 3]
    );
    let (q, s) = (8, 16);
    for shard in shards {
        let d = dir.path().join(shard["path"].as_str().unwrap());
        let n = shard["samples"].as_u64().unwrap() as usize;
        let (dt, sh, images) = read_npy(&d.join("images.npy"));
        assert_eq!((dt.as_str(), sh), ("<f2", vec![n, q, 3, s, s]));
        let (dt, sh, e) = read_npy(&d.join("intensities.npy"));
        assert_eq!((dt.as_str(), sh), ("<f4", vec![n, q, 3]));
        let (dt, sh, l) = read_npy(&d.join("lights.npy"));
        assert_eq!((dt.as_str(), sh), ("<f4", vec![n, q, 3]));
        let (dt, sh, nrm) = read_npy(&d.join("normals.npy"));
        assert_eq!((dt.as_str(), sh), ("<f4", vec![n, 3, s, s]));
        let (dt, sh, mask) = read_npy(&d.join("mask.npy"));
        assert_eq!((dt.as_str(), sh), ("|u1", vec![n, s, s]));
        let (images, e, l, nrm) = (f16s(&images), f32s(&e), f32s(&l), f32s(&nrm));
        assert_eq!(images.len(), n * q * 3 * s * s);
        assert!(
            images
                .iter()
                .all(|v| v.is_finite() && *v <= 1.0 && *v > -0.06)
        );
        assert!(mask.iter().all(|&m| m <= 1));
        for k in 0..n {
            let on = mask[k * s * s..(k + 1) * s * s]
                .iter()
                .filter(|&&m| m == 1)
                .count();
            assert!(
                on as f32 >= 0.3 * (s * s) as f32 || on > 0,
                "sample {k} has {on} object pixels"
            );
            for p in 0..s * s {
                let v = [0, 1, 2].map(|c| nrm[(k * 3 + c) * s * s + p]);
                let len = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
                if mask[k * s * s + p] == 1 {
                    assert!((len - 1.0).abs() < 1e-4 && v[2] > -1e-3, "normal {v:?}");
                } else {
                    assert_eq!(len, 0.0);
                }
            }
            let mean_e: f32 = e[k * q * 3..(k + 1) * q * 3].iter().sum::<f32>() / (q * 3) as f32;
            assert!((mean_e - 1.0).abs() < 1e-4, "{mean_e}");
        }
        for d in l.chunks_exact(3) {
            let len = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
            assert!((len - 1.0).abs() < 1e-5 && d[2] >= 70f32.to_radians().cos() - 1e-5);
        }
        let meta: Vec<serde_json::Value> =
            serde_json::from_slice(&fs::read(d.join("samples.json")).unwrap()).unwrap();
        assert_eq!(meta.len(), n);
        for m in &meta {
            for key in ["shape", "material", "seed", "index", "sensor", "lights"] {
                assert!(m.get(key).is_some(), "samples.json lacks {key}");
            }
        }
    }
    // A second run into the same folder is refused and leaves it intact.
    let before = fs::read(dir.path().join("shard-00000/images.npy")).unwrap();
    assert!(matches!(
        dataset::generate(&cfg, dir.path(), false, &quiet),
        Err(DatasetError::Exists(_))
    ));
    assert_eq!(
        fs::read(dir.path().join("shard-00000/images.npy")).unwrap(),
        before
    );
}

#[test]
fn same_seed_gives_the_same_bytes_on_any_number_of_threads() {
    let cfg = small(12);
    let run = |threads: usize, dir: &Path| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| dataset::generate(&cfg, dir, false, &quiet))
            .unwrap();
    };
    let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    run(1, a.path());
    run(3, b.path());
    for f in [
        "images.npy",
        "intensities.npy",
        "lights.npy",
        "normals.npy",
        "mask.npy",
        "samples.json",
    ] {
        for shard in ["shard-00000", "shard-00001"] {
            let (x, y) = (
                fs::read(a.path().join(shard).join(f)).unwrap(),
                fs::read(b.path().join(shard).join(f)).unwrap(),
            );
            assert!(x == y, "{shard}/{f} differs");
        }
    }
    // Another seed gives other data.
    let c = tempfile::tempdir().unwrap();
    dataset::generate(
        &DatasetConfig {
            seed: 43,
            ..cfg.clone()
        },
        c.path(),
        false,
        &quiet,
    )
    .unwrap();
    assert_ne!(
        fs::read(a.path().join("shard-00000/images.npy")).unwrap(),
        fs::read(c.path().join("shard-00000/images.npy")).unwrap()
    );
}

#[test]
fn shadows_only_darken_and_lights_below_the_horizon_give_black() {
    use rig_sim::dataset::sample;
    let base = DatasetConfig {
        noise: false,
        images: 16,
        size: 24,
        ..small(1)
    };
    let shadowless = DatasetConfig {
        shadows: false,
        ..base.clone()
    };
    let (mut darker, mut total) = (0usize, 0usize);
    for i in 0..40 {
        let a = sample::make(&base, i);
        let b = sample::make(&shadowless, i);
        assert_eq!(a.normals, b.normals);
        assert_eq!(a.lights, b.lights);
        let npx = 24 * 24;
        for k in 0..16 {
            let l = &a.lights[k * 3..k * 3 + 3];
            for p in 0..npx {
                let n = [0, 1, 2].map(|c| a.normals[c * npx + p]);
                let nl = n[0] * l[0] + n[1] * l[1] + n[2] * l[2];
                for c in 0..3 {
                    let (x, y) = (
                        a.images[(k * 3 + c) * npx + p].to_f32(),
                        b.images[(k * 3 + c) * npx + p].to_f32(),
                    );
                    assert!(x <= y + 1e-3, "a shadow brightened sample {i}");
                    if a.mask[p] == 1 && nl < 0.0 {
                        assert_eq!(y, 0.0, "light behind the surface gives black");
                    }
                    if x + 1e-3 < y {
                        darker += 1;
                    }
                    total += 1;
                }
            }
        }
    }
    let frac = darker as f64 / total as f64;
    assert!(frac > 0.005 && frac < 0.4, "cast-shadow fraction {frac}");
}

#[test]
fn bad_settings_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    for cfg in [
        DatasetConfig {
            shard_size: 1001,
            ..small(5)
        },
        DatasetConfig {
            samples: 0,
            ..small(5)
        },
        DatasetConfig {
            max_polar_deg: 95.0,
            ..small(5)
        },
        DatasetConfig {
            material_weights: [0.0; 5],
            ..small(5)
        },
    ] {
        assert!(matches!(
            dataset::generate(&cfg, dir.path(), false, &quiet),
            Err(DatasetError::Config(_))
        ));
    }
    assert!(!dir.path().join("dataset.json").exists());
}
