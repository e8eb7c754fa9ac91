//! What happens to a capture after its frames are in: the stack is stored, a worker
//! reconstructs it, the outputs and quality figures are stored. Runs as a task of its own
//! while the rig takes the next capture.

use std::sync::Arc;

use rig_diligent::{ErrorStats, Stack};
use tokio::sync::OwnedSemaphorePermit;
use tokio::time::Instant;
use tokio_util::sync::CancellationToken;

use super::inspection;
use super::panic::panic_message;
use super::shared::Shared;
use super::traits::{BoxError, Captured};
use crate::errors::chain as error_chain;
use crate::record::{CaptureState, Failure, FailureKind};
use crate::store::{CaptureMeta, GroundTruthError, Quality, Timestamp};

/// Checks what the sequencer returned before it is stored.
pub(super) fn check_stack(c: &mut Captured) -> Result<(), String> {
    c.stack
        .validate()
        .map_err(|e| format!("the rig returned an unusable stack: {e}"))?;
    if let Some(gt) = &c.ground_truth
        && gt.dim() != (c.stack.height(), c.stack.width(), 3)
    {
        return Err(format!(
            "the ground truth is {:?}, the frames {}x{}",
            gt.shape(),
            c.stack.height(),
            c.stack.width()
        ));
    }
    Ok(())
}

/// Quality figures of the stack itself.
pub(super) fn stack_quality(stack: &Stack, q: &mut Quality) {
    let pixels = stack.mask_pixels();
    q.object_pixels = Some(pixels as u64);
    if pixels == 0 {
        return;
    }
    // A 16-bit sample at full scale; anything there may have been clipped.
    let full = 1.0 - 0.5 / 65535.0;
    let mut saturated = 0u64;
    for frame in &stack.frames {
        for ((y, x), &m) in stack.mask.indexed_iter() {
            if m {
                saturated += (0..3).filter(|&c| frame[[y, x, c]] >= full).count() as u64;
            }
        }
    }
    q.saturated_fraction = Some(saturated as f64 / (3 * pixels * stack.len()) as f64);
    if let Some(dark) = &stack.dark {
        let mut sum = 0.0f64;
        for ((y, x), &m) in stack.mask.indexed_iter() {
            if m {
                sum += (0..3).map(|c| f64::from(dark[[y, x, c]])).sum::<f64>();
            }
        }
        q.dark_mean = Some(sum / (3 * pixels) as f64);
    }
}

/// A captured stack on disk, shared between the reconstruction and the quality figures.
pub(super) struct Stored {
    stack: Arc<Stack>,
    ground_truth: Option<Arc<rig_diligent::NormalMap>>,
    ground_truth_depth: Option<Arc<ndarray::Array2<f32>>>,
}

/// Stores the captured stack as the capture's folder (atomically, synced), before the
/// capture is announced `captured` and the robot is told it may move: what the robot was
/// told is in is on disk. Sets `store_ms`; a failure is the capture's `storage` failure.
pub(super) async fn store_stack(
    sh: &Arc<Shared>,
    meta: &mut CaptureMeta,
    captured: Captured,
) -> Result<Stored, Failure> {
    let stored = Stored {
        stack: Arc::new(captured.stack),
        ground_truth: captured.ground_truth.map(Arc::new),
        ground_truth_depth: captured.ground_truth_depth.map(Arc::new),
    };
    let t = Instant::now();
    let store = sh.store().clone();
    let mut m = meta.clone();
    let (s, gt, gtd) = (
        stored.stack.clone(),
        stored.ground_truth.clone(),
        stored.ground_truth_depth.clone(),
    );
    let written = tokio::task::spawn_blocking(move || {
        let r = store.write_stack(&mut m, &s, gt.as_deref(), gtd.as_deref());
        (m, r)
    })
    .await;
    let store_ms = Some(t.elapsed().as_millis() as u64);
    match written {
        Ok((m, Ok(()))) => {
            *meta = m;
            meta.timings.store_ms = store_ms;
            Ok(stored)
        }
        Ok((_, Err(e))) => {
            meta.timings.store_ms = store_ms;
            Err(Failure::new(
                FailureKind::Storage,
                format!("storing the stack: {e}"),
            ))
        }
        Err(e) => Err(Failure::new(
            FailureKind::Storage,
            format!("storing the stack panicked: {}", panic_message(e)),
        )),
    }
}

/// Reconstructs and finishes one captured stack, stored already ([`store_stack`]). `slot`
/// is held until the end: it bounds the stacks in memory.
pub(super) async fn after_capture(
    sh: Arc<Shared>,
    mut meta: CaptureMeta,
    stored: Stored,
    cancel: CancellationToken,
    slot: OwnedSemaphorePermit,
) {
    let _slot = slot;
    let Stored {
        stack,
        ground_truth,
        ground_truth_depth,
    } = stored;

    if cancel.is_cancelled() {
        let f = sh.stop_failure("after the frames were in; the frames are kept");
        sh.fail(&mut meta, f).await;
        return;
    }
    if !meta.request.reconstruct {
        sh.advance(&mut meta, CaptureState::Done).await;
        return;
    }

    let worker = tokio::select! {
        p = sh.worker() => p,
        _ = cancel.cancelled() => {
            let f = sh.stop_failure("before reconstruction; the frames are kept");
            sh.fail(&mut meta, f).await;
            return;
        }
    };
    meta.timings.reconstruct_started = Some(Timestamp::now());
    if !sh.advance(&mut meta, CaptureState::Reconstructing).await {
        return;
    }
    let t = Instant::now();
    let rec = sh.reconstructor().clone();
    let s = stack.clone();
    let solver = meta.request.solver;
    let (inspection, asked) = (sh.options().inspection.clone(), meta.request.inspect);
    let result = tokio::task::spawn_blocking(move || {
        let r = rec.reconstruct(&s, solver)?;
        // On the same worker: inspection is part of the reconstruction's cost.
        let i = inspection::run(&s, &r, &inspection, asked);
        Ok::<_, BoxError>((r, i))
    })
    .await;
    drop(worker);
    meta.timings.reconstruct_ms = Some(t.elapsed().as_millis() as u64);
    if cancel.is_cancelled() {
        let f = sh.stop_failure("while reconstructing; the frames are kept");
        sh.fail(&mut meta, f).await;
        return;
    }
    let (r, inspected) = match result {
        Ok(Ok(r)) => r,
        Ok(Err(e)) => {
            sh.fail(
                &mut meta,
                Failure::new(FailureKind::Reconstruction, error_chain(e.as_ref())),
            )
            .await;
            return;
        }
        Err(e) => {
            let f = Failure::new(
                FailureKind::Reconstruction,
                format!("the solver panicked: {}", panic_message(e)),
            );
            sh.fail(&mut meta, f).await;
            return;
        }
    };
    let want = (stack.height(), stack.width(), 3);
    if r.normals.dim() != want {
        let f = Failure::new(
            FailureKind::Reconstruction,
            format!(
                "the solver returned a {:?} map for a {}x{} stack",
                r.normals.shape(),
                want.0,
                want.1
            ),
        );
        sh.fail(&mut meta, f).await;
        return;
    }
    meta.quality.solver = r.figures.clone();
    meta.quality.lighting = r.lighting.clone();
    meta.versions.extend(r.versions.clone());
    let inspected = inspection::record(&mut meta, inspected);
    if let Some(gt) = &ground_truth {
        match ErrorStats::compare(&r.normals, gt, &stack.mask) {
            Ok(e) => {
                let depth = match (&r.depth, &ground_truth_depth) {
                    (Some(d), Some(t)) if stack.rig.is_some() && d.dim() == t.dim() => Some(
                        rig_diligent::metrics::DepthError::compare(d, t, &stack.mask),
                    ),
                    _ => None,
                };
                meta.quality.ground_truth = Some(GroundTruthError {
                    pixels: e.pixels as u64,
                    mean_deg: e.mean_deg,
                    median_deg: e.median_deg,
                    under_10: e.under_10,
                    under_20: e.under_20,
                    depth_rms_mm: depth.map(|d| d.rms),
                    depth_shape_rms_mm: depth.map(|d| d.shape_rms),
                    depth_offset_mm: depth.map(|d| d.mean_offset),
                })
            }
            Err(e) => tracing::warn!(id = %meta.id, error = %e, "no ground-truth comparison"),
        }
    }

    let store = sh.store().clone();
    let mut m = meta.clone();
    let written = tokio::task::spawn_blocking(move || {
        let res = store.write_outputs(
            &mut m,
            &r.normals,
            &stack.mask,
            r.depth.as_ref().zip(r.mesh.as_deref()),
            inspected.as_ref(),
        );
        (m, res)
    })
    .await;
    match written {
        Ok((m, Ok(()))) => meta = m,
        Ok((_, Err(e))) => {
            sh.fail(
                &mut meta,
                Failure::new(FailureKind::Storage, format!("storing the normal map: {e}")),
            )
            .await;
            return;
        }
        Err(e) => {
            let f = Failure::new(
                FailureKind::Storage,
                format!("storing the normal map panicked: {}", panic_message(e)),
            );
            sh.fail(&mut meta, f).await;
            return;
        }
    }
    sh.advance(&mut meta, CaptureState::Done).await;
}
