//! [`Event`]: what the scheduler broadcasts, for the HTTP event stream and anyone else.

use serde::{Deserialize, Serialize};

use crate::record::{CaptureState, Failure};
use crate::store::{CaptureId, Timestamp};

/// One thing that happened. Serialised as JSON with a `type` field:
/// `{"type":"state","id":"...","state":"captured","at":"2026-12-14T10:15:30.123Z"}`,
/// `{"type":"frame","id":"...","index":3,"total":17,"led":2}`,
/// `{"type":"deleted","id":"..."}`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum Event {
    /// A capture changed state; also sent when it is created (`queued`).
    State {
        /// The capture.
        id: CaptureId,
        /// Its new state.
        state: CaptureState,
        /// Why it failed, for `failed`.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        error: Option<Failure>,
        /// When.
        at: Timestamp,
    },
    /// A frame of a capture arrived.
    Frame {
        /// The capture.
        id: CaptureId,
        /// Position in the capture, from 0 (the dark frame, where one is taken).
        index: usize,
        /// Frames in the whole capture, the dark frame included.
        total: usize,
        /// The lit LED; none for the dark frame.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        led: Option<crate::hw::leds::Led>,
    },
    /// A capture was deleted.
    Deleted {
        /// The capture.
        id: CaptureId,
    },
}

impl Event {
    /// The capture the event is about.
    pub fn id(&self) -> &CaptureId {
        match self {
            Event::State { id, .. } | Event::Frame { id, .. } | Event::Deleted { id } => id,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn json_shape_is_pinned() {
        let id = CaptureId::parse("c1").unwrap();
        let e = Event::Frame {
            id: id.clone(),
            index: 0,
            total: 17,
            led: None,
        };
        assert_eq!(
            serde_json::to_string(&e).unwrap(),
            r#"{"type":"frame","id":"c1","index":0,"total":17}"#
        );
        let e = Event::State {
            id,
            state: CaptureState::Captured,
            error: None,
            at: Timestamp::from_unix_ms(0),
        };
        let s = serde_json::to_string(&e).unwrap();
        assert_eq!(
            s,
            r#"{"type":"state","id":"c1","state":"captured","at":"1970-01-01T00:00:00.000Z"}"#
        );
        assert_eq!(serde_json::from_str::<Event>(&s).unwrap(), e);
    }
}
