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
    /// Reads a request from JSON. A solver's name is a value, as exposure and LEDs are, so
    /// an unknown one is [`RequestError::Invalid`], not a malformed request.
    pub fn from_json(body: &[u8]) -> Result<CaptureRequest, RequestError> {
        let value: serde_json::Value = serde_json::from_slice(body)?;
        // serde would take a struct from an array of its fields in order, too.
        if !value.is_object() {
            return Err(RequestError::Json(serde::de::Error::custom(
                "a capture request is a JSON object",
            )));
        }
        if let Some(serde_json::Value::String(name)) = value.get("solver") {
            name.parse::<SolverKind>()
                .map_err(|e| InvalidRequest::new("solver", e.to_string()))?;
        }
        Ok(serde_json::from_value(value)?)
    }

    /// Checks every field; the refusal names the field.
    pub fn validate(&self) -> Result<(), InvalidRequest> {
        if let Some(lights) = &self.lights {
            if lights.is_empty() || lights.len() > 256 {
                return Err(InvalidRequest::new(
                    "lights",
                    "lights: give 1 to 256 LED numbers",
                ));
            }
            let mut seen = std::collections::HashSet::new();
            if let Some(d) = lights.iter().find(|l| !seen.insert(**l)) {
                return Err(InvalidRequest::new(
                    "lights",
                    format!("lights: LED {d} is listed twice"),
                ));
            }
        }
        if let Some(e) = self.exposure_us
            && !(1..=10_000_000).contains(&e)
        {
            return Err(InvalidRequest::new(
                "exposure_us",
                format!("exposure_us: {e} is outside 1..=10000000 microseconds"),
            ));
        }
        if let Some(p) = &self.pose {
            p.validate()
                .map_err(|e| InvalidRequest::new("pose", format!("pose: {e}")))?;
        }
        if let Some(t) = &self.tag {
            validate_tag(t).map_err(|e| InvalidRequest::new("tag", e))?;
        }
        Ok(())
    }
}

/// A request refused for one of its values: this rig, these limits. HTTP answers 422
/// `invalid_request`, the robot line `ERR <seq> invalid`.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{message}")]
pub struct InvalidRequest {
    /// The request's field (`lights`, `exposure_us`, `pose`, `tag`, `solver`).
    pub field: &'static str,
    /// What is wrong, for people; it names the field.
    pub message: String,
}

impl InvalidRequest {
    /// A refusal of `field`.
    pub fn new(field: &'static str, message: impl Into<String>) -> InvalidRequest {
        InvalidRequest {
            field,
            message: message.into(),
        }
    }
}

/// Why [`CaptureRequest::from_json`] gave no request.
#[derive(Debug, thiserror::Error)]
pub enum RequestError {
    /// Not JSON, or not a request's shape (an unknown field, a wrong type).
    #[error(transparent)]
    Json(#[from] serde_json::Error),
    /// A value this daemon does not know.
    #[error(transparent)]
    Invalid(#[from] InvalidRequest),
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
        assert_eq!(r.validate().unwrap_err().field, "tag");
        let r = CaptureRequest {
            lights: Some(vec![3, 1, 3]),
            ..Default::default()
        };
        let e = r.validate().unwrap_err();
        assert_eq!(
            (e.field, e.to_string().as_str()),
            ("lights", "lights: LED 3 is listed twice")
        );
        let r = CaptureRequest {
            pose: Some(Pose {
                position: [0.0; 3],
                orientation: [0.0, 0.0, 0.0, 2.0],
            }),
            ..Default::default()
        };
        assert!(r.validate().unwrap_err().to_string().starts_with("pose: "));
    }

    #[test]
    fn an_unknown_solver_is_a_value_refused_and_a_wrong_shape_is_json() {
        match CaptureRequest::from_json(br#"{"solver":"magic","tag":"a"}"#) {
            Err(RequestError::Invalid(e)) => {
                assert_eq!(e.field, "solver");
                assert!(e.message.contains("cnn, ls or robust"), "{e}");
            }
            other => panic!("{other:?}"),
        }
        for shape in [
            &br#"{"solver":3}"#[..],
            br#"{"tagg":"x"}"#,
            b"{",
            br#"{"exposure_us":-1}"#,
            // Found by schemathesis: serde reads a struct from an array of its fields.
            b"[null, null]",
            b"[]",
            b"3",
        ] {
            assert!(
                matches!(CaptureRequest::from_json(shape), Err(RequestError::Json(_))),
                "{}",
                String::from_utf8_lossy(shape)
            );
        }
        let r = CaptureRequest::from_json(br#"{"solver":"ls","reconstruct":false}"#).unwrap();
        assert_eq!((r.solver, r.reconstruct), (Some(SolverKind::Ls), false));
    }
}
