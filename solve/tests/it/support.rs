//! What several test files share: the real DiLiGenT ball, read once.

use std::sync::OnceLock;

use rig_diligent::folder::read_ground_truth;
use rig_diligent::{NormalMap, Stack};

/// The ball's stack and true normals, or `None` (the calling test is skipped) when the data
/// is absent; see `rig_diligent::testdata`.
pub fn ball() -> Option<&'static (Stack, NormalMap)> {
    static BALL: OnceLock<(Stack, NormalMap)> = OnceLock::new();
    let dir = rig_diligent::testdata::find("diligent-ball")?;
    Some(BALL.get_or_init(|| {
        let stack = rig_diligent::read_folder(&dir).unwrap();
        let gt = read_ground_truth(&dir).unwrap().unwrap();
        (stack, gt)
    }))
}
