//! Embeds the shipped model (`model/weights/mtpscnn.onnx` and its card) when the checkout has
//! it: sets `cfg(rig_solve_embedded_model)` and `RIG_SOLVE_MODEL_DIR` for `solve::cnn::embedded`.

use std::path::Path;

fn main() {
    println!("cargo::rustc-check-cfg=cfg(rig_solve_embedded_model)");
    let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("../model");
    let dir = model.join("weights");
    // Watch the weights folder, or the model folder until the weights folder appears
    // (watching a missing path would rerun this on every build).
    let watch = if dir.is_dir() { &dir } else { &model };
    println!("cargo::rerun-if-changed={}", watch.display());
    if dir.join("mtpscnn.onnx").is_file() && dir.join("mtpscnn.json").is_file() {
        println!("cargo::rustc-cfg=rig_solve_embedded_model");
        println!("cargo::rustc-env=RIG_SOLVE_MODEL_DIR={}", dir.display());
    }
}
