//! Fakes of the two seams, for tests here, in `daemon/tests/` and of the HTTP layer:
//! [`FakeSequencer`] renders a Lambertian sphere under a ring of lights (with ground truth)
//! in virtual time; [`FakeReconstructor`] solves it by least squares. Both can be held at a
//! gate, made to fail, and counted.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::Duration;

use ndarray::{Array2, Array3};
use rig_diligent::{NormalMap, Stack, linalg};
use rig_solve::SolverKind;
use tokio::sync::Semaphore;

use super::{BoxError, Captured, FrameInfo, FrameSink, Reconstruction, Reconstructor, Sequencer};
use crate::record::{CaptureRequest, InvalidRequest};

/// A simulated rig in virtual time: `leds` lights on a cone 30 degrees around the view
/// axis, a Lambertian sphere filling most of an `h` x `w` frame, ambient light 0.01 (so the
/// dark frame matters), one `frame_time` sleep per frame.
#[derive(Debug)]
pub struct FakeSequencer {
    leds: usize,
    size: (usize, usize),
    frame_time: Duration,
    gate: Option<Arc<Semaphore>>,
    fail_on: Vec<usize>,
    hang_on: Vec<usize>,
    down: Arc<Mutex<Option<String>>>,
    calls: AtomicUsize,
    lit: Arc<AtomicBool>,
    running: Arc<AtomicUsize>,
    max_running: Arc<AtomicUsize>,
}

impl Default for FakeSequencer {
    fn default() -> Self {
        FakeSequencer::new()
    }
}

/// Turns the fake's LEDs off when a capture ends in any way, as a real sequencer must.
struct LedGuard {
    lit: Arc<AtomicBool>,
    running: Arc<AtomicUsize>,
}

impl Drop for LedGuard {
    fn drop(&mut self) {
        self.lit.store(false, Ordering::SeqCst);
        self.running.fetch_sub(1, Ordering::SeqCst);
    }
}

impl FakeSequencer {
    /// 8 LEDs, 24 x 24 frames, 10 ms a frame.
    pub fn new() -> FakeSequencer {
        FakeSequencer {
            leds: 8,
            size: (24, 24),
            frame_time: Duration::from_millis(10),
            gate: None,
            fail_on: Vec::new(),
            hang_on: Vec::new(),
            down: Arc::default(),
            calls: AtomicUsize::new(0),
            lit: Arc::new(AtomicBool::new(false)),
            running: Arc::new(AtomicUsize::new(0)),
            max_running: Arc::new(AtomicUsize::new(0)),
        }
    }

    /// With `n` LEDs.
    pub fn with_leds(mut self, n: usize) -> Self {
        self.leds = n;
        self
    }

    /// With frames of `h` x `w`.
    pub fn with_size(mut self, h: usize, w: usize) -> Self {
        self.size = (h, w);
        self
    }

    /// With this much (virtual) time per frame.
    pub fn with_frame_time(mut self, d: Duration) -> Self {
        self.frame_time = d;
        self
    }

    /// Each capture waits for a permit of the returned semaphore before its first frame.
    pub fn gated(mut self) -> (Self, Arc<Semaphore>) {
        let gate = Arc::new(Semaphore::new(0));
        self.gate = Some(gate.clone());
        (self, gate)
    }

    /// Capture number `call` (from 0) fails after its dark frame, as an unplugged camera.
    pub fn fail_on(mut self, call: usize) -> Self {
        self.fail_on.push(call);
        self
    }

    /// Capture number `call` (from 0) never ends on its own (with an LED lit).
    pub fn hang_on(mut self, call: usize) -> Self {
        self.hang_on.push(call);
        self
    }

    /// A handle that takes the fake rig down (`Some(why)`) and brings it back (`None`).
    pub fn down_switch(&self) -> Arc<Mutex<Option<String>>> {
        self.down.clone()
    }

    /// Captures started so far.
    pub fn calls(&self) -> usize {
        self.calls.load(Ordering::SeqCst)
    }

    /// Whether an LED is lit now.
    pub fn leds_on(&self) -> bool {
        self.lit.load(Ordering::SeqCst)
    }

    /// The most captures that ever ran at once (the rig allows one).
    pub fn max_concurrent(&self) -> usize {
        self.max_running.load(Ordering::SeqCst)
    }

    fn lights(&self, request: &CaptureRequest) -> Vec<u16> {
        request
            .lights
            .clone()
            .unwrap_or_else(|| (0..self.leds as u16).collect())
    }
}

/// Direction of LED `k` of `n`: on a cone 30 degrees around +z.
pub fn ring_light(k: u16, n: usize) -> [f32; 3] {
    let phi = 2.0 * std::f32::consts::PI * f32::from(k) / n as f32;
    let t = 30f32.to_radians();
    [t.sin() * phi.cos(), t.sin() * phi.sin(), t.cos()]
}

/// The sphere's true normals (zero off the object) and mask for an `h` x `w` frame; the
/// object is where the normal is within 50 degrees of the view axis, so no pixel is in
/// shadow under [`ring_light`]s.
pub fn sphere(h: usize, w: usize) -> (NormalMap, Array2<bool>) {
    rig_diligent::synthetic::sphere(h, w, 50f32.to_radians().sin().powi(2))
}

#[async_trait::async_trait]
impl Sequencer for FakeSequencer {
    fn down(&self) -> Option<String> {
        self.down.lock().expect("fake down switch").clone()
    }

    fn check(&self, request: &CaptureRequest) -> Result<(), InvalidRequest> {
        if let Some(l) = request
            .lights
            .as_ref()
            .and_then(|l| l.iter().find(|&&l| usize::from(l) >= self.leds))
        {
            return Err(InvalidRequest::new(
                "lights",
                format!("lights: this rig has LEDs 0 to {}, not {l}", self.leds - 1),
            ));
        }
        Ok(())
    }

    async fn capture(
        &self,
        request: &CaptureRequest,
        frames: FrameSink,
    ) -> Result<Captured, BoxError> {
        let call = self.calls.fetch_add(1, Ordering::SeqCst);
        let now = self.running.fetch_add(1, Ordering::SeqCst) + 1;
        self.max_running.fetch_max(now, Ordering::SeqCst);
        let _guard = LedGuard {
            lit: self.lit.clone(),
            running: self.running.clone(),
        };
        if let Some(g) = &self.gate {
            g.acquire().await.expect("gate open").forget();
        }
        let (h, w) = self.size;
        let (gt, mask) = sphere(h, w);
        let leds = self.lights(request);
        let total = leds.len() + 1;
        tokio::time::sleep(self.frame_time).await;
        let ambient = 0.01f32;
        frames.frame(FrameInfo {
            index: 0,
            total,
            led: None,
        });
        if self.fail_on.contains(&call) {
            return Err("camera: no frame within 1 s (unplugged?)".into());
        }
        let mut stack = Stack {
            names: Vec::new(),
            frames: Vec::new(),
            lights: Vec::new(),
            intensities: Vec::new(),
            mask: mask.clone(),
            dark: Some(Array3::from_elem((h, w, 3), ambient)),
            rig: None,
        };
        for (k, &led) in leds.iter().enumerate() {
            self.lit.store(true, Ordering::SeqCst);
            if self.hang_on.contains(&call) {
                std::future::pending::<()>().await;
            }
            tokio::time::sleep(self.frame_time).await;
            let l = ring_light(led, self.leds);
            let frame = Array3::from_shape_fn((h, w, 3), |(y, x, _)| {
                let s = gt[[y, x, 0]] * l[0] + gt[[y, x, 1]] * l[1] + gt[[y, x, 2]] * l[2];
                ambient + 0.8 * s.max(0.0)
            });
            self.lit.store(false, Ordering::SeqCst);
            stack.names.push(format!("{:03}.png", k + 1));
            stack.frames.push(frame);
            stack.lights.push(l);
            stack.intensities.push([1.0; 3]);
            frames.frame(FrameInfo {
                index: k + 1,
                total,
                led: rig_proto::Led::try_from(led).ok(),
            });
        }
        let mut versions = BTreeMap::new();
        versions.insert("camera".to_owned(), "fake".to_owned());
        Ok(Captured {
            stack,
            ground_truth: Some(gt),
            ground_truth_depth: None,
            versions,
        })
    }
}

/// A blocking gate: each [`Gate::open`] lets that many waiters through.
#[derive(Debug, Default)]
pub struct Gate {
    permits: Mutex<usize>,
    cv: Condvar,
}

impl Gate {
    /// Lets `n` more waiters through.
    pub fn open(&self, n: usize) {
        *self.permits.lock().expect("gate") += n;
        self.cv.notify_all();
    }

    fn pass(&self) {
        let mut p = self.permits.lock().expect("gate");
        while *p == 0 {
            p = self.cv.wait(p).expect("gate");
        }
        *p -= 1;
    }
}

/// Least squares on the grey level after dark subtraction: exact for the fake sphere up
/// to 16-bit quantisation. Solvers `ls` (default) and `robust`, which here is always +z (a
/// wrong answer for tests of the quality figures).
#[derive(Debug, Default)]
pub struct FakeReconstructor {
    gate: Option<Arc<Gate>>,
    fail: Option<String>,
    calls: AtomicUsize,
    cancelled: AtomicUsize,
}

impl FakeReconstructor {
    /// Least squares, no gate.
    pub fn new() -> Self {
        FakeReconstructor::default()
    }

    /// Each reconstruction waits at the returned gate.
    pub fn gated(mut self) -> (Self, Arc<Gate>) {
        let g = Arc::new(Gate::default());
        self.gate = Some(g.clone());
        (self, g)
    }

    /// Every reconstruction fails with `message`.
    pub fn failing(mut self, message: &str) -> Self {
        self.fail = Some(message.to_owned());
        self
    }

    /// Reconstructions started so far.
    pub fn calls(&self) -> usize {
        self.calls.load(Ordering::SeqCst)
    }

    /// Reconstructions that found themselves cancelled after the gate.
    pub fn cancelled(&self) -> usize {
        self.cancelled.load(Ordering::SeqCst)
    }
}

impl Reconstructor for FakeReconstructor {
    /// `ls` (a real least-squares fit) and `robust`, which here gives flat normals
    /// (`+z` on the mask), so that tests can tell which one ran.
    fn solvers(&self) -> Vec<SolverKind> {
        vec![SolverKind::Ls, SolverKind::Robust]
    }

    /// Past the gate, a cancelled reconstruction stops, as a real solver does between rounds.
    fn reconstruct_cancellable(
        &self,
        stack: &Stack,
        solver: Option<SolverKind>,
        cancelled: &dyn Fn() -> bool,
    ) -> Result<Reconstruction, BoxError> {
        self.calls.fetch_add(1, Ordering::SeqCst);
        if let Some(g) = &self.gate {
            g.pass();
        }
        if cancelled() {
            self.cancelled.fetch_add(1, Ordering::SeqCst);
            return Err("cancelled".into());
        }
        if let Some(m) = &self.fail {
            return Err(m.clone().into());
        }
        let (h, w) = (stack.height(), stack.width());
        let mut normals = Array3::zeros((h, w, 3));
        let mut figures = BTreeMap::new();
        if solver == Some(SolverKind::Robust) {
            for ((y, x), &m) in stack.mask.indexed_iter() {
                if m {
                    normals[[y, x, 2]] = 1.0;
                }
            }
        } else {
            let inv = linalg::inverse3(linalg::normal_matrix(&stack.lights))
                .ok_or("the lights are degenerate")?
                .map(|row| row.map(|v| v as f32));
            let mut residual = 0.0f64;
            for ((y, x), &m) in stack.mask.indexed_iter() {
                if !m {
                    continue;
                }
                let mut b = [0f32; 3];
                let grey: Vec<f32> = stack
                    .frames
                    .iter()
                    .enumerate()
                    .map(|(k, f)| {
                        (0..3)
                            .map(|c| {
                                let d = stack.dark.as_ref().map_or(0.0, |d| d[[y, x, c]]);
                                (f[[y, x, c]] - d).max(0.0) / stack.intensities[k][c]
                            })
                            .sum::<f32>()
                            / 3.0
                    })
                    .collect();
                for (l, i) in stack.lights.iter().zip(&grey) {
                    for c in 0..3 {
                        b[c] += l[c] * i;
                    }
                }
                let g: Vec<f32> = (0..3)
                    .map(|r| (0..3).map(|c| inv[r][c] * b[c]).sum())
                    .collect();
                let norm = (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt();
                if norm > 0.0 {
                    for c in 0..3 {
                        normals[[y, x, c]] = g[c] / norm;
                    }
                }
                for (l, i) in stack.lights.iter().zip(&grey) {
                    let p = l[0] * g[0] + l[1] * g[1] + l[2] * g[2];
                    residual += f64::from((p - i) * (p - i));
                }
            }
            let n = (stack.mask_pixels() * stack.len()).max(1);
            figures.insert("residual_rms".to_owned(), (residual / n as f64).sqrt());
        }
        let mut versions = BTreeMap::new();
        versions.insert(
            "solver".to_owned(),
            format!("fake-{}", solver.unwrap_or(SolverKind::Ls)),
        );
        Ok(Reconstruction {
            normals,
            figures,
            versions,
            depth: None,
            mesh: None,
            lighting: None,
        })
    }
}
