//! Triangle meshes from depth: one vertex per object pixel (its surface point through the
//! camera, with its normal), two triangles per 2 x 2 block of object pixels, written as
//! binary little-endian PLY (`mesh.ply`).
//!
//! # Format
//! ```text
//! ply
//! format binary_little_endian 1.0
//! comment rig-solve mesh: millimetres, x right, y up, z toward the camera
//! element vertex N
//! property float x / y / z / nx / ny / nz
//! element face F
//! property list uchar int vertex_indices
//! end_header
//! ```
//! Triangles are counter-clockwise seen from the camera (their normals face it). A block
//! whose depths differ by more than `max_step` pixel pitches (an occluding edge) gets no
//! triangles, so the mesh does not draw a curtain between a part and what lies behind it.

use std::io::Write;

use ndarray::{Array2, Array3};
use rig_diligent::rig_model::CameraModel;

/// A mesh: vertices in millimetres (or pixels without a rig model), unit vertex normals
/// and triangles.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Mesh {
    /// Vertex positions.
    pub vertices: Vec<[f32; 3]>,
    /// Vertex normals.
    pub normals: Vec<[f32; 3]>,
    /// Triangles, counter-clockwise seen from the camera.
    pub faces: Vec<[u32; 3]>,
}

/// The largest depth difference inside a block that is still a surface, in pixel pitches.
pub const MAX_STEP: f64 = 8.0;

impl Mesh {
    /// The mesh of `depth` inside `mask`, seen through `camera`, with `normals`.
    pub fn from_depth(
        depth: &Array2<f32>,
        normals: &Array3<f32>,
        mask: &Array2<bool>,
        camera: &CameraModel,
    ) -> Mesh {
        let (h, w) = mask.dim();
        let mut index = Array2::<u32>::from_elem((h, w), u32::MAX);
        let mut mesh = Mesh::default();
        for ((y, x), &m) in mask.indexed_iter() {
            if m {
                index[[y, x]] = mesh.vertices.len() as u32;
                let p = camera.point(y as f64, x as f64, f64::from(depth[[y, x]]));
                mesh.vertices.push(p.map(|v| v as f32));
                mesh.normals
                    .push([normals[[y, x, 0]], normals[[y, x, 1]], normals[[y, x, 2]]]);
            }
        }
        for y in 0..h.saturating_sub(1) {
            for x in 0..w.saturating_sub(1) {
                // a b     (row y)
                // c d     (row y + 1); rows go down, so a-c-b is counter-clockwise seen
                // from the camera (y up).
                let ids = [
                    index[[y, x]],
                    index[[y, x + 1]],
                    index[[y + 1, x]],
                    index[[y + 1, x + 1]],
                ];
                if ids.contains(&u32::MAX) {
                    continue;
                }
                let ds = [
                    depth[[y, x]],
                    depth[[y, x + 1]],
                    depth[[y + 1, x]],
                    depth[[y + 1, x + 1]],
                ];
                let lo = ds.iter().copied().fold(f32::MAX, f32::min);
                let hi = ds.iter().copied().fold(f32::MIN, f32::max);
                let pitch = camera.pitch_at(f64::from(lo));
                if f64::from(hi - lo) > MAX_STEP * pitch {
                    continue;
                }
                let [a, b, c, d] = ids;
                mesh.faces.push([a, c, b]);
                mesh.faces.push([b, c, d]);
            }
        }
        mesh
    }

    /// The mesh as binary PLY.
    pub fn to_ply(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(64 + self.vertices.len() * 24 + self.faces.len() * 13);
        write!(
            out,
            "ply\nformat binary_little_endian 1.0\ncomment rig-solve mesh: millimetres, x right, \
             y up, z toward the camera\nelement vertex {}\nproperty float x\nproperty float y\n\
             property float z\nproperty float nx\nproperty float ny\nproperty float nz\n\
             element face {}\nproperty list uchar int vertex_indices\nend_header\n",
            self.vertices.len(),
            self.faces.len()
        )
        .expect("writing to a Vec");
        for (p, n) in self.vertices.iter().zip(&self.normals) {
            for v in p.iter().chain(n) {
                out.extend_from_slice(&v.to_le_bytes());
            }
        }
        for f in &self.faces {
            out.push(3);
            for i in f {
                out.extend_from_slice(&(*i as i32).to_le_bytes());
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn camera(h: usize, w: usize) -> CameraModel {
        CameraModel::Orthographic {
            width: w,
            height: h,
            mm_per_pixel: 0.5,
            position_mm: [0.0, 0.0, 100.0],
        }
    }

    #[test]
    fn faces_only_inside_the_mask_and_facing_the_camera() {
        let (h, w) = (4, 5);
        let mut mask = Array2::from_elem((h, w), true);
        mask[[0, 0]] = false;
        let depth = Array2::from_elem((h, w), 90.0f32);
        let mut normals = Array3::zeros((h, w, 3));
        normals.slice_mut(ndarray::s![.., .., 2]).fill(1.0);
        let m = Mesh::from_depth(&depth, &normals, &mask, &camera(h, w));
        assert_eq!(m.vertices.len(), 19);
        // 3 x 4 blocks, one touches the masked-out corner.
        assert_eq!(m.faces.len(), 2 * 11);
        for f in &m.faces {
            let [a, b, c] = f.map(|i| m.vertices[i as usize]);
            let e1 = [b[0] - a[0], b[1] - a[1]];
            let e2 = [c[0] - a[0], c[1] - a[1]];
            assert!(e1[0] * e2[1] - e1[1] * e2[0] > 0.0, "clockwise face {f:?}");
        }
        // Depth 90 from a camera at z = 100: the surface at z = 10.
        assert!(m.vertices.iter().all(|v| (v[2] - 10.0).abs() < 1e-5));
    }

    #[test]
    fn no_curtain_across_an_occluding_step() {
        let (h, w) = (3, 4);
        let mask = Array2::from_elem((h, w), true);
        let mut depth = Array2::from_elem((h, w), 90.0f32);
        depth.slice_mut(ndarray::s![.., 2..]).fill(60.0);
        let normals = Array3::zeros((h, w, 3));
        let m = Mesh::from_depth(&depth, &normals, &mask, &camera(h, w));
        // Blocks in columns 0-1 and 2-3 are surfaces; the one across 1-2 is cut.
        assert_eq!(m.faces.len(), 2 * 2 * 2);
    }

    #[test]
    fn ply_header_and_size() {
        let m = Mesh {
            vertices: vec![[0.0; 3], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
            normals: vec![[0.0, 0.0, 1.0]; 3],
            faces: vec![[0, 1, 2]],
        };
        let ply = m.to_ply();
        let text = String::from_utf8_lossy(&ply);
        let header_end = text.find("end_header\n").unwrap() + "end_header\n".len();
        assert!(text.starts_with("ply\nformat binary_little_endian 1.0\n"));
        assert!(text.contains("element vertex 3\n") && text.contains("element face 1\n"));
        assert_eq!(ply.len() - header_end, 3 * 24 + 13);
        let x1 = f32::from_le_bytes(ply[header_end + 24..header_end + 28].try_into().unwrap());
        assert_eq!(x1, 1.0);
    }
}
