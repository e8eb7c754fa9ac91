//! What is recorded about a capture: its request and state (from [`crate::record`]),
//! timings, quality figures and versions. [`CaptureMeta`] is both the catalogue row and the
//! capture folder's `meta.json`.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::{CaptureId, Timestamp};
use crate::record::{CaptureRequest, CaptureState, Failure, Pose, Trigger};

/// When each step happened (wall clock) and how long it took (monotonic clock, ms).
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Timings {
    /// When the capture was asked for.
    pub created: Timestamp,
    /// When the rig started on it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub started: Option<Timestamp>,
    /// When the last frame was in.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub frames_in: Option<Timestamp>,
    /// When the solver started.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reconstruct_started: Option<Timestamp>,
    /// When it became done or failed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub finished: Option<Timestamp>,
    /// Time spent queued.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub queue_ms: Option<u64>,
    /// Time the rig took for the frames.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub capture_ms: Option<u64>,
    /// Time writing the stack to disk.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub store_ms: Option<u64>,
    /// Time the solver took.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reconstruct_ms: Option<u64>,
}

impl Timings {
    /// Timings of a capture created at `at`.
    pub fn new(at: Timestamp) -> Timings {
        Timings {
            created: at,
            started: None,
            frames_in: None,
            reconstruct_started: None,
            finished: None,
            queue_ms: None,
            capture_ms: None,
            store_ms: None,
            reconstruct_ms: None,
        }
    }
}

/// Angular error of the result against the ground truth (simulated captures only).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct GroundTruthError {
    /// Object pixels compared.
    pub pixels: u64,
    /// Mean angular error, degrees.
    pub mean_deg: f64,
    /// Median angular error, degrees.
    pub median_deg: f64,
    /// Fraction of pixels under 10 degrees.
    pub under_10: f64,
    /// Fraction of pixels under 20 degrees.
    pub under_20: f64,
    /// RMS error of the integrated depth against the true depth, millimetres.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub depth_rms_mm: Option<f64>,
    /// The same once the mean offset is taken out (the shape's error), millimetres.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub depth_shape_rms_mm: Option<f64>,
    /// Mean of depth less truth (positive: estimated farther), millimetres.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub depth_offset_mm: Option<f64>,
}

/// Quality figures: of the stack (known when the frames are in) and of the result.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Quality {
    /// Object pixels in the mask.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub object_pixels: Option<u64>,
    /// Fraction of object pixel values (all frames, all channels) at full scale.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub saturated_fraction: Option<f64>,
    /// Mean level of the dark frame over the object (ambient light and black level).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dark_mean: Option<f64>,
    /// Figures the solver reports (name -> value).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub solver: BTreeMap<String, f64>,
    /// Error against the ground truth, where the capture has one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ground_truth: Option<GroundTruthError>,
    /// The lighting model the solve used, and its near-field rounds (normal change and
    /// mean depth per round).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lighting: Option<rig_solve::nearfield::Report>,
    /// Defects the inspection found, when the capture was inspected.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub defects: Option<u64>,
}

/// Shape of the stored stack.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct StackInfo {
    /// Number of lit frames.
    pub frames: usize,
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Whether a dark frame was taken.
    pub dark: bool,
}

/// Everything recorded about one capture: the catalogue row and `meta.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CaptureMeta {
    /// The id.
    pub id: CaptureId,
    /// The request's tag, for searching.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tag: Option<String>,
    /// The request's pose.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pose: Option<Pose>,
    /// What was asked for.
    pub request: CaptureRequest,
    /// What started it.
    pub trigger: Trigger,
    /// Where it is.
    pub state: CaptureState,
    /// Why it failed, when it did.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<Failure>,
    /// When things happened.
    pub timings: Timings,
    /// Quality figures.
    #[serde(default)]
    pub quality: Quality,
    /// Versions of what made it (`rigd`, and what the rig and solver report).
    #[serde(default)]
    pub versions: BTreeMap<String, String>,
    /// The stack's shape, once stored.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stack: Option<StackInfo>,
    /// Files in the capture folder that are complete and may be served (relative paths,
    /// `meta.json` not included). Anything else in the folder is not part of the capture.
    #[serde(default)]
    pub files: Vec<String>,
    /// The inspection's units, figures and files, or why it failed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub inspection: Option<InspectionMeta>,
}

impl CaptureMeta {
    /// This record as JSON (`pretty` for `meta.json`), checked to read back: a row or
    /// `meta.json` that cannot be read would make the capture unreachable, and serde_json
    /// writes a NaN or an infinity as `null`, which a plain number field then refuses.
    pub(crate) fn to_checked_json(&self, pretty: bool) -> Result<Vec<u8>, super::Error> {
        let v = if pretty {
            serde_json::to_vec_pretty(self)
        } else {
            serde_json::to_vec(self)
        }
        .expect("CaptureMeta serialises");
        serde_json::from_slice::<CaptureMeta>(&v).map_err(|source| super::Error::Unrecordable {
            id: self.id.clone(),
            source,
        })?;
        Ok(v)
    }

    /// A queued capture.
    pub fn new(id: CaptureId, request: CaptureRequest, trigger: Trigger, at: Timestamp) -> Self {
        let mut versions = BTreeMap::new();
        versions.insert("rigd".to_owned(), env!("CARGO_PKG_VERSION").to_owned());
        CaptureMeta {
            id,
            tag: request.tag.clone(),
            pose: request.pose,
            request,
            trigger,
            state: CaptureState::Queued,
            error: None,
            timings: Timings::new(at),
            quality: Quality::default(),
            versions,
            stack: None,
            files: Vec::new(),
            inspection: None,
        }
    }

    /// Marks the capture failed now.
    pub fn fail(&mut self, failure: Failure) {
        self.state = CaptureState::Failed;
        self.error = Some(failure);
        self.timings.finished = Some(Timestamp::now());
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::record::FailureKind;

    #[test]
    fn meta_json_shape() {
        let id = CaptureId::parse("c1").unwrap();
        let at = Timestamp::from_unix_ms(1_800_000_000_000);
        let mut m = CaptureMeta::new(id, CaptureRequest::default(), Trigger::Http, at);
        m.fail(Failure::new(FailureKind::Timeout, "too slow"));
        let v: serde_json::Value = serde_json::to_value(&m).unwrap();
        assert_eq!(v["state"], "failed");
        assert_eq!(v["error"]["kind"], "timeout");
        assert_eq!(v["trigger"]["kind"], "http");
        assert_eq!(v["timings"]["created"], "2027-01-15T08:00:00.000Z");
        assert_eq!(v["versions"]["rigd"], env!("CARGO_PKG_VERSION"));
        let back: CaptureMeta = serde_json::from_value(v).unwrap();
        assert_eq!(back, m);
    }
}

/// What `meta.json` records of a capture's inspection.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct InspectionMeta {
    /// Units, figures and the options used; none when it failed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub summary: Option<rig_solve::inspect::Summary>,
    /// Why there is no inspection, when it failed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    /// Each inspection file and what it holds.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub files: BTreeMap<String, String>,
}

impl InspectionMeta {
    /// The record of a finished inspection.
    pub fn of(i: &rig_solve::inspect::Inspection) -> Self {
        InspectionMeta {
            summary: Some(i.summary.clone()),
            error: None,
            files: rig_solve::inspect::files::FILES
                .iter()
                .map(|(n, what)| ((*n).to_owned(), (*what).to_owned()))
                .collect(),
        }
    }

    /// The record of a failed one.
    pub fn failed(error: String) -> Self {
        InspectionMeta {
            summary: None,
            error: Some(error),
            files: BTreeMap::new(),
        }
    }
}
