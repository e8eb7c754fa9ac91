//! What is recorded about a capture: its request, pose, state, timings, quality figures and
//! versions. [`CaptureMeta`] is both the catalogue row and the capture folder's `meta.json`.

use std::collections::BTreeMap;
use std::fmt;
use std::str::FromStr;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use serde::{Deserialize, Serialize};

use super::CaptureId;

/// A wall-clock instant, milliseconds since the Unix epoch; written as RFC 3339 in UTC
/// (`2026-12-14T10:15:30.123Z`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Timestamp(i64);

impl Timestamp {
    /// Now.
    pub fn now() -> Timestamp {
        Timestamp::from(SystemTime::now())
    }

    /// From milliseconds since the epoch.
    pub fn from_unix_ms(ms: i64) -> Timestamp {
        Timestamp(ms)
    }

    /// Milliseconds since the epoch.
    pub fn unix_ms(self) -> i64 {
        self.0
    }

    /// RFC 3339 in UTC with milliseconds.
    pub fn to_rfc3339(self) -> String {
        let t = UNIX_EPOCH + Duration::from_millis(self.0.max(0) as u64);
        humantime::format_rfc3339_millis(t).to_string()
    }
}

impl From<SystemTime> for Timestamp {
    fn from(t: SystemTime) -> Timestamp {
        Timestamp(
            t.duration_since(UNIX_EPOCH)
                .map(|d| d.as_millis() as i64)
                .unwrap_or(0),
        )
    }
}

impl fmt::Display for Timestamp {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.to_rfc3339())
    }
}

impl FromStr for Timestamp {
    type Err = String;
    /// RFC 3339 in UTC (`2026-12-14T10:15:30Z`, with or without fraction and `Z`).
    fn from_str(s: &str) -> Result<Timestamp, String> {
        humantime::parse_rfc3339_weak(s)
            .map(Timestamp::from)
            .map_err(|e| format!("{s:?} is not an RFC 3339 UTC time ({e})"))
    }
}

impl Serialize for Timestamp {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&self.to_rfc3339())
    }
}

impl<'de> Deserialize<'de> for Timestamp {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Timestamp, D::Error> {
        let s = String::deserialize(d)?;
        s.parse().map_err(serde::de::Error::custom)
    }
}

/// Where a capture is in its life. `Done` and `Failed` are final.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CaptureState {
    /// Waiting for the rig.
    Queued,
    /// The rig is taking the frames.
    Capturing,
    /// Every frame is in (the robot may move); the stack is being stored.
    Captured,
    /// A solver is computing the normal map.
    Reconstructing,
    /// Finished: frames stored and, if asked, the normal map.
    Done,
    /// Finished without a result; [`CaptureMeta::error`] says why.
    Failed,
}

impl CaptureState {
    /// All states, in life order.
    pub const ALL: [CaptureState; 6] = [
        CaptureState::Queued,
        CaptureState::Capturing,
        CaptureState::Captured,
        CaptureState::Reconstructing,
        CaptureState::Done,
        CaptureState::Failed,
    ];

    /// The state's name (`queued`, ...), as in JSON and the catalogue.
    pub fn as_str(self) -> &'static str {
        match self {
            CaptureState::Queued => "queued",
            CaptureState::Capturing => "capturing",
            CaptureState::Captured => "captured",
            CaptureState::Reconstructing => "reconstructing",
            CaptureState::Done => "done",
            CaptureState::Failed => "failed",
        }
    }

    /// `Done` or `Failed`.
    pub fn is_final(self) -> bool {
        matches!(self, CaptureState::Done | CaptureState::Failed)
    }

    /// Whether every frame had been taken when the capture got to this state (`Failed`
    /// says nothing, so it is false).
    pub fn frames_in(self) -> bool {
        matches!(
            self,
            CaptureState::Captured | CaptureState::Reconstructing | CaptureState::Done
        )
    }
}

impl fmt::Display for CaptureState {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for CaptureState {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        CaptureState::ALL
            .into_iter()
            .find(|c| c.as_str() == s)
            .ok_or_else(|| {
                format!("unknown state {s:?} (queued, capturing, captured, reconstructing, done, failed)")
            })
    }
}

/// The robot's pose when it asked for the capture, as it sent it: position (its units,
/// usually mm) and orientation as a unit quaternion.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// x, y, z.
    pub position: [f64; 3],
    /// qx, qy, qz, qw.
    pub orientation: [f64; 4],
}

impl Pose {
    /// Checks that every number is finite and the quaternion has unit length (within 1 %).
    pub fn validate(&self) -> Result<(), String> {
        if self
            .position
            .iter()
            .chain(&self.orientation)
            .any(|v| !v.is_finite())
        {
            return Err("pose values must be finite numbers".into());
        }
        let n = self.orientation.iter().map(|v| v * v).sum::<f64>().sqrt();
        if (n - 1.0).abs() > 0.01 {
            return Err(format!(
                "the orientation quaternion has length {n:.4}, not 1 (order qx qy qz qw)"
            ));
        }
        Ok(())
    }
}

/// What was asked for. Everything is optional; the rig's defaults fill the rest.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CaptureRequest {
    /// LED numbers to use, in this order; none means every LED of the rig.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lights: Option<Vec<u16>>,
    /// Exposure per frame in microseconds; none means the rig's default.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub exposure_us: Option<u32>,
    /// The robot's pose.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pose: Option<Pose>,
    /// A label to find the capture by (1-64 of `A-Z a-z 0-9 . _ -`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tag: Option<String>,
    /// Solver name; none means the daemon's default.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub solver: Option<String>,
    /// Whether to compute the normal map (default true); false stores the frames only.
    #[serde(default = "yes")]
    pub reconstruct: bool,
}

fn yes() -> bool {
    true
}

impl Default for CaptureRequest {
    fn default() -> Self {
        CaptureRequest {
            lights: None,
            exposure_us: None,
            pose: None,
            tag: None,
            solver: None,
            reconstruct: true,
        }
    }
}

/// Longest tag accepted.
pub const MAX_TAG_LEN: usize = 64;

/// Checks a tag: 1-64 ASCII letters, digits, `.`, `_` or `-` (one token on the robot line).
pub fn validate_tag(tag: &str) -> Result<(), String> {
    if tag.is_empty() || tag.len() > MAX_TAG_LEN {
        return Err(format!("tag must be 1 to {MAX_TAG_LEN} characters"));
    }
    if !tag
        .bytes()
        .all(|b| b.is_ascii_alphanumeric() || matches!(b, b'.' | b'_' | b'-'))
    {
        return Err(format!(
            "tag {:?} may only hold ASCII letters, digits, '.', '_' and '-'",
            tag.chars().take(80).collect::<String>()
        ));
    }
    Ok(())
}

impl CaptureRequest {
    /// Checks every field; the message names the field.
    pub fn validate(&self) -> Result<(), String> {
        if let Some(lights) = &self.lights {
            if lights.is_empty() || lights.len() > 256 {
                return Err("lights: give 1 to 256 LED numbers".into());
            }
            let mut seen = std::collections::HashSet::new();
            if let Some(d) = lights.iter().find(|l| !seen.insert(**l)) {
                return Err(format!("lights: LED {d} is listed twice"));
            }
        }
        if let Some(e) = self.exposure_us
            && !(1..=10_000_000).contains(&e)
        {
            return Err(format!(
                "exposure_us: {e} is outside 1..=10000000 microseconds"
            ));
        }
        if let Some(p) = &self.pose {
            p.validate().map_err(|e| format!("pose: {e}"))?;
        }
        if let Some(t) = &self.tag {
            validate_tag(t)?;
        }
        if let Some(s) = &self.solver
            && (s.is_empty()
                || s.len() > 32
                || !s
                    .bytes()
                    .all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'-'))
        {
            return Err("solver: 1-32 of a-z, 0-9 and '-'".into());
        }
        Ok(())
    }
}

/// What started a capture.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub enum Trigger {
    /// An HTTP request.
    #[default]
    Http,
    /// A `CAPTURE` line from a robot.
    Robot {
        /// The robot's sequence number.
        seq: u32,
        /// The robot's address.
        peer: String,
    },
    /// The robot digital input on the LED controller.
    Input,
}

/// Why a capture failed; the kebab-case names are stable codes (JSON, robot `ERR`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FailureKind {
    /// Cancelled on request.
    Cancelled,
    /// The capture took longer than the configured limit.
    Timeout,
    /// The rig (LED controller, camera) failed.
    Sequencer,
    /// The solver failed.
    Reconstruction,
    /// Writing to the data directory failed.
    Storage,
    /// The daemon stopped (or crashed) before the capture finished.
    Interrupted,
}

impl FailureKind {
    /// The stable code (`cancelled`, `timeout`, ...).
    pub fn as_str(self) -> &'static str {
        match self {
            FailureKind::Cancelled => "cancelled",
            FailureKind::Timeout => "timeout",
            FailureKind::Sequencer => "sequencer",
            FailureKind::Reconstruction => "reconstruction",
            FailureKind::Storage => "storage",
            FailureKind::Interrupted => "interrupted",
        }
    }
}

impl fmt::Display for FailureKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Why a capture failed.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Failure {
    /// The stable code.
    pub kind: FailureKind,
    /// What happened, for people.
    pub message: String,
}

impl Failure {
    /// A failure of `kind`.
    pub fn new(kind: FailureKind, message: impl Into<String>) -> Failure {
        Failure {
            kind,
            message: message.into(),
        }
    }
}

impl fmt::Display for Failure {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.kind, self.message)
    }
}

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
}

impl CaptureMeta {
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

    #[test]
    fn timestamps_round_trip() {
        let t: Timestamp = "2026-12-14T10:15:30.123Z".parse().unwrap();
        assert_eq!(t.to_rfc3339(), "2026-12-14T10:15:30.123Z");
        assert_eq!(t.unix_ms() % 1000, 123);
        let u: Timestamp = "2026-12-14T10:15:30Z".parse().unwrap();
        assert_eq!(t.unix_ms() - u.unix_ms(), 123);
        assert!("yesterday".parse::<Timestamp>().is_err());
    }

    #[test]
    fn request_json_defaults_and_checks() {
        let r: CaptureRequest = serde_json::from_str("{}").unwrap();
        assert!(r.reconstruct);
        assert!(r.validate().is_ok());
        assert!(serde_json::from_str::<CaptureRequest>(r#"{"tagg":"x"}"#).is_err());
        let r: CaptureRequest =
            serde_json::from_str(r#"{"tag":"a b","lights":[1,2],"reconstruct":false}"#).unwrap();
        assert!(!r.reconstruct);
        assert!(r.validate().unwrap_err().contains("tag"));
        let r = CaptureRequest {
            lights: Some(vec![3, 1, 3]),
            ..Default::default()
        };
        assert_eq!(r.validate().unwrap_err(), "lights: LED 3 is listed twice");
        let r = CaptureRequest {
            pose: Some(Pose {
                position: [0.0; 3],
                orientation: [0.0, 0.0, 0.0, 2.0],
            }),
            ..Default::default()
        };
        assert!(r.validate().unwrap_err().starts_with("pose: "));
    }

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
