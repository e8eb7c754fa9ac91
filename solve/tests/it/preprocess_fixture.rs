//! The daemon's `rms-v1` and `azimuth-v1` against the fixture the Python side writes
//! (`model/fixtures/preprocess/`, from `python3 -m mtpscnn.fixtures`): training and
//! inference must preprocess identically.

use std::fs::File;
use std::path::PathBuf;

use ndarray::{Array1, Array2, Array3, Array4, ArrayD, Axis, Ix4};
use ndarray_npy::ReadNpyExt;
use rig_diligent::Stack;
use rig_solve::preprocess::{Prepared, rms_normalise};

fn fixture<T: ndarray_npy::ReadableElement>(name: &str) -> ArrayD<T> {
    let path = PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../model/fixtures/preprocess"
    ))
    .join(format!("{name}.npy"));
    ArrayD::<T>::read_npy(File::open(&path).unwrap_or_else(|e| panic!("{path:?}: {e}"))).unwrap()
}

fn triples(a: ArrayD<f32>) -> Vec<[f32; 3]> {
    a.outer_iter().map(|r| [r[0], r[1], r[2]]).collect()
}

#[test]
fn matches_the_python_fixture() {
    let frames: Array4<f32> = fixture::<f32>("frames").into_dimensionality().unwrap();
    let dark: Array3<f32> = fixture::<f32>("dark").into_dimensionality().unwrap();
    let mask: Array2<u8> = fixture::<u8>("mask").into_dimensionality().unwrap();
    let order: Array1<i64> = fixture::<i64>("order").into_dimensionality().unwrap();
    let want: Array4<f32> = fixture::<f32>("expected_images")
        .into_dimensionality::<Ix4>()
        .unwrap();
    let want_lights = triples(fixture::<f32>("expected_lights"));
    let q = frames.len_of(Axis(0));
    let stack = Stack {
        names: (0..q).map(|k| format!("{k}")).collect(),
        frames: frames.outer_iter().map(|f| f.to_owned()).collect(),
        lights: triples(fixture::<f32>("lights")),
        intensities: triples(fixture::<f32>("intensities")),
        mask: mask.mapv(|m| m != 0),
        dark: Some(dark),
        rig: None,
    };
    let mut p = Prepared::new(&stack, 0, 1).unwrap();
    // The fixture's mask spans the frame, so there is no crop to undo.
    assert_eq!(p.images.dim(), want.dim());
    let order: Vec<usize> = order.iter().map(|&i| i as usize).collect();
    assert_eq!(p.order, order);
    for (a, b) in p.lights.iter().zip(&want_lights) {
        assert_eq!(a, b);
    }
    rms_normalise(&mut p.images);
    let worst = p
        .images
        .iter()
        .zip(want.iter())
        .map(|(a, b)| (a - b).abs() / b.abs().max(1.0))
        .fold(0.0f32, f32::max);
    assert!(worst < 1e-5, "largest difference {worst}");
    // The pixel below the dark frame stays exactly zero, as do pixels off the mask.
    assert!(
        want.iter()
            .zip(p.images.iter())
            .all(|(b, a)| (*b == 0.0) == (*a == 0.0))
    );
}
