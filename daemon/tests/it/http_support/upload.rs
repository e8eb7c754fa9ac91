//! Multipart bodies for `POST /v1/reconstructions`, built from the fake sphere.

use ndarray::{Array2, Array3};
use rigd::capture::fake::{ring_light, sphere};

/// One part.
pub struct Part {
    pub name: String,
    pub file_name: Option<String>,
    pub data: Vec<u8>,
}

/// An upload being put together.
pub struct Upload {
    pub parts: Vec<Part>,
    pub ground_truth: Array3<f32>,
    pub mask: Array2<bool>,
}

pub const BOUNDARY: &str = "rigd-test-boundary-7MA4YWxkTrZu0gW";

fn png16(frame: &Array3<f32>) -> Vec<u8> {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("f.png");
    rig_diligent::png::write_frame16(&p, frame.view()).unwrap();
    std::fs::read(p).unwrap()
}

fn mask_png(mask: &Array2<bool>) -> Vec<u8> {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("m.png");
    rig_diligent::png::write_mask(&p, mask).unwrap();
    std::fs::read(p).unwrap()
}

impl Upload {
    /// `q` frames of the 24 x 24 fake sphere under ring lights, with directions,
    /// intensities and the mask; no dark frame, no ambient.
    pub fn sphere(q: usize) -> Upload {
        let (gt, mask) = sphere(24, 24);
        let mut parts = Vec::new();
        let mut dirs = String::new();
        let mut ints = String::new();
        for k in 0..q {
            let l = ring_light(k as u16, q);
            let frame = Array3::from_shape_fn((24, 24, 3), |(y, x, _)| {
                let s = gt[[y, x, 0]] * l[0] + gt[[y, x, 1]] * l[1] + gt[[y, x, 2]] * l[2];
                0.8 * s.max(0.0)
            });
            parts.push(Part {
                name: "frames".into(),
                file_name: Some(format!("{:03}.png", k + 1)),
                data: png16(&frame),
            });
            dirs.push_str(&format!("{} {} {}\n", l[0], l[1], l[2]));
            ints.push_str("1 1 1\n");
        }
        parts.push(Part {
            name: "light_directions.txt".into(),
            file_name: Some("light_directions.txt".into()),
            data: dirs.into_bytes(),
        });
        parts.push(Part {
            name: "light_intensities.txt".into(),
            file_name: Some("light_intensities.txt".into()),
            data: ints.into_bytes(),
        });
        parts.push(Part {
            name: "mask.png".into(),
            file_name: Some("mask.png".into()),
            data: mask_png(&mask),
        });
        Upload {
            parts,
            ground_truth: gt,
            mask,
        }
    }

    /// Adds a text part.
    pub fn text(mut self, name: &str, value: &str) -> Upload {
        self.parts.push(Part {
            name: name.into(),
            file_name: None,
            data: value.as_bytes().to_vec(),
        });
        self
    }

    /// Removes the parts named `name`.
    pub fn without(mut self, name: &str) -> Upload {
        self.parts.retain(|p| p.name != name);
        self
    }

    /// Replaces the data of the first part named `name`.
    pub fn replace(mut self, name: &str, data: &[u8]) -> Upload {
        let p = self
            .parts
            .iter_mut()
            .find(|p| p.name == name)
            .expect("part");
        p.data = data.to_vec();
        self
    }

    /// Replaces the data of the `k`-th part named `name` (0-based).
    pub fn replace_nth(mut self, name: &str, k: usize, data: &[u8]) -> Upload {
        let p = self
            .parts
            .iter_mut()
            .filter(|p| p.name == name)
            .nth(k)
            .expect("part");
        p.data = data.to_vec();
        self
    }

    /// Gives the `k`-th frame (0-based) another file name.
    pub fn rename_frame(mut self, k: usize, file_name: &str) -> Upload {
        let p = self
            .parts
            .iter_mut()
            .filter(|p| p.name == "frames")
            .nth(k)
            .expect("frame");
        p.file_name = Some(file_name.into());
        self
    }

    /// The body and its content type.
    pub fn build(&self) -> (Vec<u8>, String) {
        let mut b = Vec::new();
        for p in &self.parts {
            b.extend_from_slice(format!("--{BOUNDARY}\r\n").as_bytes());
            match &p.file_name {
                Some(f) => b.extend_from_slice(
                    format!(
                        "Content-Disposition: form-data; name=\"{}\"; filename=\"{f}\"\r\nContent-Type: application/octet-stream\r\n\r\n",
                        p.name
                    )
                    .as_bytes(),
                ),
                None => b.extend_from_slice(
                    format!("Content-Disposition: form-data; name=\"{}\"\r\n\r\n", p.name).as_bytes(),
                ),
            }
            b.extend_from_slice(&p.data);
            b.extend_from_slice(b"\r\n");
        }
        b.extend_from_slice(format!("--{BOUNDARY}--\r\n").as_bytes());
        (b, format!("multipart/form-data; boundary={BOUNDARY}"))
    }
}
