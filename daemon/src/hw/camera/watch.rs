//! [`WatchedCamera`]: any [`Camera`] with a record of how its last calls went, so that
//! `/v1/rig` and `/readyz` say when the camera has stopped answering instead of `up` for
//! as long as the process lives.
//!
//! A camera is down after [`DOWN_AFTER`] failed calls in a row, or at once when the backend
//! says it is disconnected; the next frame it delivers brings it back up. A refused setting
//! ([`CameraError::Config`]) is the request's fault, not the camera's, and counts for
//! nothing.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use async_trait::async_trait;

use super::{Camera, CameraError, CameraInfo, CameraSettings, Frame};

/// Failed calls in a row after which the camera is reported down.
pub const DOWN_AFTER: u32 = 3;

/// How the camera's calls have gone lately.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct CameraHealth {
    /// Failed calls since the last success.
    pub consecutive_failures: u32,
    /// The last failure's message (kept after the camera recovers).
    pub last_error: Option<String>,
    /// Whether the backend said the camera is gone, since the last frame.
    pub disconnected: bool,
    /// Frames delivered since start.
    pub frames: u64,
}

impl CameraHealth {
    /// Whether captures can expect frames from it.
    pub fn up(&self) -> bool {
        !self.disconnected && self.consecutive_failures < DOWN_AFTER
    }
}

/// A [`Camera`] that records the outcome of every call it passes on.
pub struct WatchedCamera {
    inner: Arc<dyn Camera>,
    health: Mutex<CameraHealth>,
}

impl WatchedCamera {
    /// Watches `inner`.
    pub fn new(inner: Arc<dyn Camera>) -> Arc<WatchedCamera> {
        Arc::new(WatchedCamera {
            inner,
            health: Mutex::new(CameraHealth::default()),
        })
    }

    /// How its calls have gone.
    pub fn health(&self) -> CameraHealth {
        self.health.lock().expect("camera health lock").clone()
    }

    fn record<T>(&self, r: Result<T, CameraError>, frame: bool) -> Result<T, CameraError> {
        let mut h = self.health.lock().expect("camera health lock");
        match &r {
            Ok(_) if frame => {
                *h = CameraHealth {
                    frames: h.frames + 1,
                    last_error: h.last_error.take(),
                    ..CameraHealth::default()
                };
            }
            Ok(_) => {}
            Err(CameraError::Config(_)) => {}
            Err(e) => {
                h.consecutive_failures = h.consecutive_failures.saturating_add(1);
                h.last_error = Some(e.to_string());
                if matches!(e, CameraError::Disconnected(_)) {
                    h.disconnected = true;
                }
                if h.consecutive_failures == DOWN_AFTER || h.disconnected {
                    tracing::warn!(error = %e, failures = h.consecutive_failures, "camera down");
                }
            }
        }
        r
    }
}

#[async_trait]
impl Camera for WatchedCamera {
    fn info(&self) -> CameraInfo {
        self.inner.info()
    }

    async fn configure(&self, settings: &CameraSettings) -> Result<(), CameraError> {
        let r = self.inner.configure(settings).await;
        self.record(r, false)
    }

    async fn start(&self) -> Result<(), CameraError> {
        let r = self.inner.start().await;
        self.record(r, false)
    }

    async fn software_trigger(&self) -> Result<(), CameraError> {
        let r = self.inner.software_trigger().await;
        self.record(r, false)
    }

    async fn next_frame(&self, timeout: Duration) -> Result<Frame, CameraError> {
        let r = self.inner.next_frame(timeout).await;
        self.record(r, true)
    }

    async fn poll_frame(&self, wait: Duration) -> Result<Option<Frame>, CameraError> {
        match self.inner.poll_frame(wait).await {
            // No frame is the answer the caller expects: nothing to record.
            Ok(None) => Ok(None),
            r => self.record(r, true),
        }
    }

    async fn stop(&self) -> Result<(), CameraError> {
        let r = self.inner.stop().await;
        self.record(r, false)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::VecDeque;

    /// Answers `next_frame` from a script; everything else succeeds.
    struct Scripted(Mutex<VecDeque<Result<(), CameraError>>>);

    #[async_trait]
    impl Camera for Scripted {
        fn info(&self) -> CameraInfo {
            CameraInfo {
                driver: "scripted".into(),
                model: "test".into(),
                serial: "0".into(),
                width: 2,
                height: 2,
                pixel_format: "RGB8".into(),
                hardware_trigger: false,
            }
        }
        async fn configure(&self, _: &CameraSettings) -> Result<(), CameraError> {
            Err(CameraError::Config("exposure out of range".into()))
        }
        async fn start(&self) -> Result<(), CameraError> {
            Ok(())
        }
        async fn software_trigger(&self) -> Result<(), CameraError> {
            Ok(())
        }
        async fn next_frame(&self, _: Duration) -> Result<Frame, CameraError> {
            self.0
                .lock()
                .unwrap()
                .pop_front()
                .expect("script")
                .map(|()| Frame {
                    image: ndarray::Array3::zeros((2, 2, 3)),
                    frame_id: 0,
                    timestamp_us: None,
                })
        }
        async fn stop(&self) -> Result<(), CameraError> {
            Ok(())
        }
    }

    fn watched(script: Vec<Result<(), CameraError>>) -> Arc<WatchedCamera> {
        WatchedCamera::new(Arc::new(Scripted(Mutex::new(script.into()))))
    }

    #[tokio::test]
    async fn a_camera_that_stops_answering_goes_down_and_comes_back_with_a_frame() {
        let t = Duration::from_millis(1);
        let timeout = || Err(CameraError::Timeout(Duration::from_secs(2)));
        let cam = watched(vec![Ok(()), timeout(), timeout(), timeout(), Ok(())]);
        assert!(cam.health().up());
        cam.next_frame(t).await.unwrap();
        assert_eq!(cam.health().frames, 1);
        for n in 1..=3 {
            assert!(cam.next_frame(t).await.is_err());
            assert_eq!(cam.health().consecutive_failures, n);
            assert_eq!(cam.health().up(), n < DOWN_AFTER, "after {n} timeouts");
        }
        let h = cam.health();
        assert!(
            h.last_error.unwrap().contains("no frame"),
            "{:?}",
            cam.health()
        );
        cam.next_frame(t).await.unwrap();
        let h = cam.health();
        assert!(
            h.up() && h.consecutive_failures == 0 && h.frames == 2,
            "{h:?}"
        );
    }

    #[tokio::test]
    async fn asking_whether_a_frame_is_there_is_not_a_failure() {
        // The sequencer's probe for a frame no step triggered: no frame is the good answer.
        let timeout = || Err(CameraError::Timeout(Duration::from_millis(20)));
        let cam = watched(vec![timeout(), timeout(), timeout(), Ok(())]);
        for _ in 0..3 {
            assert!(
                cam.poll_frame(Duration::from_millis(1))
                    .await
                    .unwrap()
                    .is_none()
            );
        }
        assert_eq!(cam.health(), CameraHealth::default());
        assert!(
            cam.poll_frame(Duration::from_millis(1))
                .await
                .unwrap()
                .is_some()
        );
        assert_eq!(cam.health().frames, 1);
    }

    #[tokio::test]
    async fn a_disconnect_is_down_at_once_and_a_refused_setting_is_not_a_failure() {
        let cam = watched(vec![Err(CameraError::Disconnected("link down".into()))]);
        let settings = CameraSettings::default();
        assert!(cam.configure(&settings).await.is_err());
        assert!(cam.health().up(), "{:?}", cam.health());
        assert_eq!(cam.health().consecutive_failures, 0);
        assert!(cam.next_frame(Duration::from_millis(1)).await.is_err());
        let h = cam.health();
        assert!(!h.up() && h.disconnected, "{h:?}");
    }
}
