//! `rigd reconstruct` and `rigd eval` end to end on the real DiLiGenT ball: the built binary
//! writes its files, and its printed figures agree with the library's.

use std::process::Command;

use rig_diligent::{ErrorStats, npy, png, require_data};

fn rigd(args: &[&str]) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_rigd"))
        .args(args)
        .output()
        .expect("run rigd");
    assert!(
        out.status.success(),
        "rigd {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

fn field(stdout: &str, key: &str) -> f64 {
    stdout
        .lines()
        .find_map(|l| l.strip_prefix(&format!("{key}: ")))
        .unwrap_or_else(|| panic!("no {key} in {stdout}"))
        .trim()
        .parse()
        .unwrap()
}

#[test]
fn reconstruct_then_eval_the_ball() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("pred");
    let ball = require_data!("diligent-ball");
    let printed = rigd(&[
        "reconstruct",
        ball.to_str().unwrap(),
        "--solver",
        "robust",
        "--lights",
        "16",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(printed.starts_with("robust: 16 lights"), "{printed}");

    // normal.npy: float32 H x W x 3, unit inside the mask, zero outside.
    let normals = npy::read_normals(&out.join("normal.npy")).unwrap();
    let mask = png::read_mask(&out.join("mask.png")).unwrap();
    assert_eq!(normals.dim(), (512, 612, 3));
    for ((y, x), &m) in mask.indexed_iter() {
        let v = [0, 1, 2].map(|c| normals[[y, x, c]]);
        let len = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        if m {
            assert!((len - 1.0).abs() < 1e-4, "({y}, {x}): {v:?}");
        } else {
            assert_eq!(len, 0.0, "({y}, {x}) is outside the mask");
        }
    }
    assert!(out.join("normal.png").is_file());

    let gt_path = ball.join("Normal_gt.npy");
    let map = tmp.path().join("err.png");
    let printed = rigd(&[
        "eval",
        out.to_str().unwrap(),
        "--gt",
        gt_path.to_str().unwrap(),
        "--error-png",
        map.to_str().unwrap(),
    ]);
    let gt = npy::read_normals(&gt_path).unwrap();
    let want = ErrorStats::compare(&normals, &gt, &mask).unwrap();
    assert_eq!(field(&printed, "pixels") as usize, want.pixels);
    assert!((field(&printed, "mean_deg") - want.mean_deg).abs() < 1e-3);
    assert!((field(&printed, "median_deg") - want.median_deg).abs() < 1e-3);
    assert!((field(&printed, "under_10") - want.under_10).abs() < 1e-3);
    assert!((field(&printed, "under_20") - want.under_20).abs() < 1e-3);
    assert!(want.mean_deg < 10.0, "{want:?}");
    let img = png::read_frame(&map).unwrap();
    assert_eq!(img.dim(), (512, 612, 3));
}

#[test]
fn bad_arguments_fail_with_a_message() {
    let ball = require_data!("diligent-ball");
    for (args, needle) in [
        (
            vec!["reconstruct", ball.to_str().unwrap(), "--lights", "97"],
            "97 lights",
        ),
        (
            vec!["reconstruct", ball.to_str().unwrap(), "--lights", "0,"],
            "start at 1",
        ),
        (
            vec!["reconstruct", ball.to_str().unwrap(), "--solver", "magic"],
            "magic",
        ),
        (
            vec!["reconstruct", "/nonexistent/folder"],
            "/nonexistent/folder",
        ),
        (
            vec![
                "reconstruct",
                ball.to_str().unwrap(),
                "--model",
                "/nonexistent/m.onnx",
            ],
            "/nonexistent/m.onnx",
        ),
    ] {
        let out = Command::new(env!("CARGO_BIN_EXE_rigd"))
            .args(&args)
            .output()
            .unwrap();
        assert!(!out.status.success(), "{args:?} succeeded");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(needle), "{args:?}: {err}");
    }
}
