//! Retention: finished captures deleted by age or by count, so that a rig left running on a
//! line does not fill its disk and then refuse every capture (`min_free_bytes`).
//!
//! A sweep walks the catalogue, newest first, and deletes through
//! [`Scheduler::delete`] (so the viewer and event streams hear [`super::Event::Deleted`])
//! every finished capture (`done` or `failed`) that is older than `max_age` or beyond the
//! `max_captures` newest finished ones. Captures still queued, capturing or reconstructing
//! are never touched and do not count. Nothing is deleted unless a limit is set.

use std::time::Duration;

use serde::Deserialize;

use super::Scheduler;
use crate::store::{CaptureId, CaptureMeta, ListQuery, Timestamp};

/// What is kept, as the configuration file's `[retention]` table sets it; no key: keep
/// everything.
#[derive(Clone, Debug, Default, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RetentionPolicy {
    /// Finished captures older than this (by creation time) are deleted.
    #[serde(default, deserialize_with = "crate::durations::duration")]
    pub max_age: Option<Duration>,
    /// At most this many finished captures are kept, the newest.
    pub max_captures: Option<u64>,
    /// How often the sweep runs (default 10 minutes; also once at start).
    #[serde(default, deserialize_with = "crate::durations::duration")]
    pub interval: Option<Duration>,
}

/// How often a sweep runs unless configured.
pub const DEFAULT_INTERVAL: Duration = Duration::from_secs(600);

impl RetentionPolicy {
    /// Whether any limit is set.
    pub fn enabled(&self) -> bool {
        self.max_age.is_some() || self.max_captures.is_some()
    }

    /// Checks ranges.
    pub fn check(&self) -> Result<(), String> {
        if self.max_age.is_some_and(|d| d < Duration::from_secs(60)) {
            return Err("max_age is under 1 minute".into());
        }
        if self.max_captures == Some(0) {
            return Err("max_captures must be at least 1".into());
        }
        if self.interval.is_some_and(|d| d < Duration::from_secs(1)) {
            return Err("interval is under 1 second".into());
        }
        Ok(())
    }

    /// Of `captures` (newest first), the ids to delete at `now`.
    pub fn select(&self, captures: &[CaptureMeta], now: Timestamp) -> Vec<CaptureId> {
        let oldest_kept = self
            .max_age
            .map(|a| now.unix_ms().saturating_sub(a.as_millis() as i64));
        let mut out = Vec::new();
        for (kept_before, m) in captures.iter().filter(|m| m.state.is_final()).enumerate() {
            let too_many = self.max_captures.is_some_and(|n| kept_before as u64 >= n);
            let too_old = oldest_kept.is_some_and(|t| m.timings.created.unix_ms() < t);
            if too_many || too_old {
                out.push(m.id.clone());
            }
        }
        out
    }
}

/// Runs one sweep: lists every capture, deletes what `policy` selects, returns how many
/// went. A capture that cannot be deleted is logged and left for the next sweep.
pub async fn sweep(scheduler: &Scheduler, policy: &RetentionPolicy) -> usize {
    if !policy.enabled() {
        return 0;
    }
    let store = scheduler.store().clone();
    let listed = tokio::task::spawn_blocking(move || {
        let mut all = Vec::new();
        let mut query = ListQuery {
            limit: crate::store::MAX_LIST_LIMIT,
            ..ListQuery::default()
        };
        loop {
            let page = store.list(&query)?;
            all.extend(page.items);
            match page.next {
                Some(c) => query.cursor = Some(c),
                None => return Ok::<_, crate::store::Error>(all),
            }
        }
    })
    .await;
    let captures = match listed {
        Ok(Ok(c)) => c,
        Ok(Err(e)) => {
            tracing::warn!(error = %e, "retention: listing the captures failed");
            return 0;
        }
        Err(e) => std::panic::resume_unwind(e.into_panic()),
    };
    let mut deleted = 0;
    for id in policy.select(&captures, Timestamp::now()) {
        match scheduler.delete(&id).await {
            Ok(()) => {
                tracing::info!(%id, "retention: deleted");
                deleted += 1;
            }
            Err(e) => tracing::warn!(%id, error = %e, "retention: delete failed"),
        }
    }
    if deleted > 0 {
        tracing::info!(deleted, "retention: old captures deleted");
    }
    deleted
}

/// Sweeps at start and then every `policy.interval` until `stop` is cancelled.
pub async fn run(
    scheduler: Scheduler,
    policy: RetentionPolicy,
    stop: tokio_util::sync::CancellationToken,
) {
    if !policy.enabled() {
        return;
    }
    let every = policy.interval.unwrap_or(DEFAULT_INTERVAL);
    loop {
        sweep(&scheduler, &policy).await;
        tokio::select! {
            _ = stop.cancelled() => return,
            _ = tokio::time::sleep(every) => {}
        }
    }
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;

    use super::*;
    use crate::capture::fake::{FakeReconstructor, FakeSequencer};
    use crate::capture::{Event, SchedulerOptions};
    use crate::record::{CaptureRequest, CaptureState, Trigger};
    use crate::store::Store;

    const DAY_MS: i64 = 86_400_000;

    fn meta(now: Timestamp, days_old: i64, state: CaptureState) -> CaptureMeta {
        let at = Timestamp::from_unix_ms(now.unix_ms() - days_old * DAY_MS);
        let mut m = CaptureMeta::new(
            CaptureId::generate(at),
            CaptureRequest::default(),
            Trigger::Http,
            at,
        );
        m.state = state;
        m
    }

    #[test]
    fn old_and_surplus_finished_captures_go_and_unfinished_ones_stay() {
        use CaptureState::*;
        let now = Timestamp::now();
        // Newest first, as the catalogue lists them.
        let list = vec![
            meta(now, 0, Queued),
            meta(now, 1, Done),
            meta(now, 2, Failed),
            meta(now, 3, Reconstructing),
            meta(now, 5, Done),
            meta(now, 40, Done),
            meta(now, 41, Capturing),
        ];
        let ids = |v: &[usize]| v.iter().map(|&i| list[i].id.clone()).collect::<Vec<_>>();
        let by_age = RetentionPolicy {
            max_age: Some(Duration::from_secs(30 * 86_400)),
            ..Default::default()
        };
        assert_eq!(by_age.select(&list, now), ids(&[5]));
        let by_count = RetentionPolicy {
            max_captures: Some(2),
            ..Default::default()
        };
        assert_eq!(by_count.select(&list, now), ids(&[4, 5]));
        let both = RetentionPolicy {
            max_age: Some(Duration::from_secs(2 * 86_400 - 60)),
            max_captures: Some(10),
            ..Default::default()
        };
        assert_eq!(both.select(&list, now), ids(&[2, 4, 5]));
        assert!(RetentionPolicy::default().select(&list, now).is_empty());
        assert!(!RetentionPolicy::default().enabled());
    }

    #[test]
    fn nonsense_limits_are_refused() {
        for (p, word) in [
            (
                RetentionPolicy {
                    max_captures: Some(0),
                    ..Default::default()
                },
                "max_captures",
            ),
            (
                RetentionPolicy {
                    max_age: Some(Duration::from_secs(5)),
                    ..Default::default()
                },
                "max_age",
            ),
        ] {
            assert!(p.check().unwrap_err().contains(word));
        }
    }

    #[tokio::test]
    async fn a_sweep_deletes_through_the_scheduler_and_tells_the_listeners() {
        let dir = tempfile::tempdir().unwrap();
        let (store, _) = Store::open(dir.path()).unwrap();
        let store = Arc::new(store);
        let mut made = Vec::new();
        for state in [CaptureState::Done, CaptureState::Failed, CaptureState::Done] {
            let mut m = store
                .create(CaptureRequest::default(), Trigger::Http)
                .unwrap();
            m.state = state;
            store.save(&m).unwrap();
            made.push(m.id);
            // Distinct creation times, so "newest" is well defined.
            tokio::time::sleep(Duration::from_millis(5)).await;
        }
        let sched = Scheduler::start(
            store.clone(),
            Arc::new(FakeSequencer::new()),
            Arc::new(FakeReconstructor::new()),
            SchedulerOptions::default(),
        );
        let mut events = sched.subscribe();
        let policy = RetentionPolicy {
            max_captures: Some(1),
            ..Default::default()
        };
        assert_eq!(sweep(&sched, &policy).await, 2);
        // The newest stays; the two older ones are gone, and said so.
        assert!(store.get(&made[2]).is_ok());
        for id in &made[..2] {
            assert!(store.get(id).is_err(), "{id} should be gone");
        }
        let mut told = Vec::new();
        while let Ok(e) = events.try_recv() {
            if let Event::Deleted { id } = e {
                told.push(id);
            }
        }
        told.sort();
        let mut want = made[..2].to_vec();
        want.sort();
        assert_eq!(told, want);
        assert_eq!(sweep(&sched, &policy).await, 0, "nothing more to do");
        sched.shutdown().await;
    }
}
