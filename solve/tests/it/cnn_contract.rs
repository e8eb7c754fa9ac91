//! The CNN refuses models that break the contract, with errors that say what differs.

use std::path::{Path, PathBuf};

use rig_solve::cnn::card::sha256_hex;
use rig_solve::{Cnn, CnnOptions, SolveError};

fn data(name: &str) -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data")).join(name)
}

fn shipped() -> PathBuf {
    PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../model/weights/mtpscnn.onnx"
    ))
}

fn card(onnx: &[u8], order: &str) -> Vec<u8> {
    format!(
        r#"{{"contract": "mtpscnn-onnx/1", "preprocess": "rms-v1", "order": "{order}",
           "receptive_radius": 3, "config": {{"width": 8, "n": 3, "l": 3}},
           "profile": "test", "onnx_sha256": "{}"}}"#,
        sha256_hex(onnx)
    )
    .into_bytes()
}

fn load(onnx: &[u8], order: &str) -> Result<Cnn, SolveError> {
    Cnn::from_bytes(
        onnx,
        &card(onnx, order),
        Path::new("m.onnx"),
        CnnOptions::default(),
    )
}

#[test]
fn a_contract_valid_graph_loads() {
    load(&std::fs::read(data("tiny.onnx")).unwrap(), "azimuth-v1").unwrap();
    // The shipped model is read from disk the same way, its card beside it.
    Cnn::load(&shipped(), CnnOptions::default()).unwrap();
}

#[test]
fn graphs_that_break_the_contract_are_refused() {
    for (file, needle) in [
        ("opset13.onnx", "opset is Some(13)"),
        ("mask2.onnx", "mask has size 2 on axis 1"),
        ("output_named_normal.onnx", "outputs are [\"normal\"]"),
        ("images_f16.onnx", "images has element type 10"),
    ] {
        let onnx = std::fs::read(data(file)).unwrap();
        let e = load(&onnx, "azimuth-v1").unwrap_err();
        assert!(matches!(e, SolveError::Contract { .. }), "{file}: {e}");
        assert!(e.to_string().contains(needle), "{file}: {e}");
    }
    // An input renamed inside the shipped graph.
    let onnx = std::fs::read(shipped()).unwrap();
    let renamed = replace(&onnx, b"lights", b"lightz");
    let e = load(&renamed, "azimuth-v1").unwrap_err().to_string();
    assert!(e.contains("inputs are") && e.contains("lightz"), "{e}");
    // Not ONNX at all.
    let e = load(b"definitely not protobuf", "azimuth-v1")
        .unwrap_err()
        .to_string();
    assert!(e.contains("m.onnx"), "{e}");
}

#[test]
fn cards_that_do_not_match_are_refused() {
    let onnx = std::fs::read(data("tiny.onnx")).unwrap();
    let e = load(&onnx, "elevation-v1").unwrap_err().to_string();
    assert!(e.contains("order") && e.contains("elevation-v1"), "{e}");
    let other = std::fs::read(data("mask2.onnx")).unwrap();
    let e = Cnn::from_bytes(
        &onnx,
        &card(&other, "azimuth-v1"),
        Path::new("m.onnx"),
        CnnOptions::default(),
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("sha256"), "{e}");
    // A missing card names the file it looked for.
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("lonely.onnx");
    std::fs::write(&path, &onnx).unwrap();
    let e = Cnn::load(&path, CnnOptions::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("lonely.json"), "{e}");
}

fn replace(bytes: &[u8], from: &[u8], to: &[u8]) -> Vec<u8> {
    assert_eq!(from.len(), to.len());
    let mut out = bytes.to_vec();
    let mut i = 0;
    let mut n = 0;
    while i + from.len() <= out.len() {
        if &out[i..i + from.len()] == from {
            out[i..i + from.len()].copy_from_slice(to);
            n += 1;
            i += from.len();
        } else {
            i += 1;
        }
    }
    assert!(n > 0);
    out
}
