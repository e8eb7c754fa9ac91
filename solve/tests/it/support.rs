//! What several test files share: the real DiLiGenT ball, read once.

use std::path::PathBuf;
use std::sync::OnceLock;

use rig_diligent::folder::read_ground_truth;
use rig_diligent::{NormalMap, Stack};

/// The ball's folder (see `rig_diligent::testdata`).
pub fn ball_dir() -> PathBuf {
    rig_diligent::testdata::data_dir().join("diligent-ball")
}

/// The ball's stack and true normals.
pub fn ball() -> &'static (Stack, NormalMap) {
    static BALL: OnceLock<(Stack, NormalMap)> = OnceLock::new();
    BALL.get_or_init(|| {
        let stack = rig_diligent::read_folder(&ball_dir()).unwrap();
        let gt = read_ground_truth(&ball_dir()).unwrap().unwrap();
        (stack, gt)
    })
}
