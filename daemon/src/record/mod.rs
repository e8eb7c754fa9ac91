//! What a capture is, apart from where it is kept: what was asked for and by whom
//! ([`CaptureRequest`], [`Pose`], [`Trigger`]), where it is in its life ([`CaptureState`]) and
//! why it failed ([`Failure`]).
//!
//! A leaf: [`crate::store`] persists these (in `meta.json` and the catalogue) and
//! [`crate::capture`] moves a capture through them; neither owns them, so neither points
//! back at the other.

pub mod request;
pub mod state;

pub use request::{
    CaptureRequest, InvalidRequest, MAX_TAG_LEN, Pose, RequestError, Trigger, validate_tag,
};
pub use state::{CaptureState, Failure, FailureKind};
