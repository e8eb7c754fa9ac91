//! What a client asks for: [`CaptureRequest`] with its [`Pose`], and what started it,
//! [`Trigger`].

use rig_solve::SolverKind;
use serde::{Deserialize, Serialize};

pub use rig_robot_proto::{MAX_TAG_LEN, Pose, validate_tag};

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
    /// The solver (`cnn`, `ls`, `robust`); none means the daemon's default.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub solver: Option<SolverKind>,
    /// Whether to compute the normal map (default true); false stores the frames only.
    #[serde(default = "yes")]
    pub reconstruct: bool,
    /// Whether to compute the inspection outputs (albedo, curvature, defects); none means
    /// the daemon's `[inspection] enabled`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub inspect: Option<bool>,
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
            inspect: None,
        }
    }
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
    /// A stack uploaded over HTTP (`POST /v1/reconstructions`), not taken by the rig.
    Upload,
}

#[cfg(test)]
mod tests {
    use super::*;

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
}
