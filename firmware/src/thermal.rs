//! Per-LED thermal accounting: continuous on-time and a duty-cycle leaky bucket.
//!
//! A LED counts as on at any level above zero (conservative: heat is not scaled by level).
//! The duty limit `d` (permille) is a leaky bucket over the window `W`: while on the bucket
//! fills at `1000 - d` per microsecond, while off it drains at `d`, and the LED is cut when
//! it holds `d * (1000 - d) * W / 1000`. A LED running at exactly duty `d` keeps the bucket
//! level; above `d` it fills. From cold a LED may burn for `d * W / 1000` microseconds
//! (5 s for 50 % over 10 s) before the duty limit cuts it, unless its on-time limit comes
//! first. `d = 1000` means no duty limit.

use rig_proto::{Fault, Led, LedLimits, MAX_LEDS, Step};

#[derive(Debug, Clone, Copy, Default)]
struct Heat {
    on_since: Option<u64>,
    bucket: u64,
}

/// Thermal state of every LED.
#[derive(Debug, Clone)]
pub struct Thermal {
    leds: [Heat; MAX_LEDS],
    last_us: u64,
    window_us: u64,
}

fn fill_rate(l: &LedLimits) -> u64 {
    1000 - duty(l)
}

fn duty(l: &LedLimits) -> u64 {
    (l.max_duty_permille as u64).min(1000)
}

fn capacity(l: &LedLimits, window_us: u64) -> u64 {
    duty(l) * fill_rate(l) * window_us / 1000
}

impl Thermal {
    /// Every LED cold and off at `now_us`.
    pub fn new(now_us: u64, window_us: u64) -> Thermal {
        Thermal {
            leds: [Heat::default(); MAX_LEDS],
            last_us: now_us,
            window_us,
        }
    }

    /// Brings the buckets up to `now_us`.
    pub fn advance(&mut self, now_us: u64, limits: &[LedLimits; MAX_LEDS]) {
        let dt = now_us.saturating_sub(self.last_us);
        self.last_us = self.last_us.max(now_us);
        for (h, l) in self.leds.iter_mut().zip(limits) {
            if h.on_since.is_some() {
                h.bucket = h.bucket.saturating_add(dt * fill_rate(l));
            } else {
                h.bucket = h.bucket.saturating_sub(dt * duty(l));
            }
        }
    }

    /// Records that `led` went on or off at `now_us` (after [`Thermal::advance`]).
    pub fn switched(&mut self, led: usize, on: bool, now_us: u64) {
        let h = &mut self.leds[led];
        match (on, h.on_since) {
            (true, None) => h.on_since = Some(now_us),
            (false, Some(_)) => h.on_since = None,
            _ => {}
        }
    }

    /// Whether `led` is on as far as the accounting knows.
    pub fn is_on(&self, led: usize) -> bool {
        self.leds[led].on_since.is_some()
    }

    /// The first LED past a limit at `now_us`, with the fault to report.
    pub fn violation(
        &self,
        now_us: u64,
        limits: &[LedLimits; MAX_LEDS],
        leds: usize,
    ) -> Option<Fault> {
        for (led, (h, l)) in Led::first(leds).zip(self.leds.iter().zip(limits)) {
            let Some(since) = h.on_since else { continue };
            if now_us.saturating_sub(since) >= l.max_on_us as u64 {
                return Some(Fault::OnTime { led });
            }
            if duty(l) < 1000 && h.bucket >= capacity(l, self.window_us) {
                return Some(Fault::Duty { led });
            }
        }
        None
    }

    /// The earliest instant a lit LED reaches a limit, if any is lit.
    pub fn next_deadline(&self, limits: &[LedLimits; MAX_LEDS]) -> Option<u64> {
        let mut next: Option<u64> = None;
        for (h, l) in self.leds.iter().zip(limits) {
            let Some(since) = h.on_since else { continue };
            let mut t = since.saturating_add(l.max_on_us as u64);
            if duty(l) < 1000 {
                let left = capacity(l, self.window_us).saturating_sub(h.bucket);
                t = t.min(self.last_us + left.div_ceil(fill_rate(l)));
            }
            next = Some(next.map_or(t, |n| n.min(t)));
        }
        next
    }

    /// Whether `led` may be switched on now: its duty bucket is not full.
    pub fn may_light(&self, led: usize, l: &LedLimits) -> bool {
        l.max_on_us > 0 && (duty(l) >= 1000 || self.leds[led].bucket < capacity(l, self.window_us))
    }

    /// Whether `steps`, started at `now_us`, would keep `led` within its limits as
    /// planned. LEDs already on and on in the first step count their on-time so far.
    pub fn admits(&self, led: usize, l: &LedLimits, steps: &[Step], now_us: u64) -> bool {
        let h = &self.leds[led];
        let mut on_for = match (h.on_since, steps.first()) {
            (Some(since), Some(s)) if s.levels[led] > 0 => now_us.saturating_sub(since),
            _ => 0,
        };
        let cap = capacity(l, self.window_us);
        let mut bucket = h.bucket;
        for s in steps {
            let dur = s.duration_us();
            if s.levels[led] > 0 {
                on_for += dur;
                bucket = bucket.saturating_add(dur * fill_rate(l));
                if on_for > l.max_on_us as u64 || (duty(l) < 1000 && bucket > cap) {
                    return false;
                }
            } else {
                on_for = 0;
                bucket = bucket.saturating_sub(dur * duty(l));
            }
        }
        true
    }
}
