//! The loaded sequence and the state of the running one.

use rig_proto::{MAX_STEPS, Nack, Step};

/// A sequence being loaded or loaded: steps arrive in order after a `LoadBegin`.
#[derive(Debug, Clone)]
pub struct Loaded {
    steps: [Step; MAX_STEPS],
    declared: u8,
    received: u8,
}

impl Default for Loaded {
    fn default() -> Self {
        Loaded {
            steps: [Step::dark(0, 1, 0); MAX_STEPS],
            declared: 0,
            received: 0,
        }
    }
}

impl Loaded {
    /// Starts loading `steps` steps, forgetting the previous sequence.
    pub fn begin(&mut self, steps: u8) -> Result<(), Nack> {
        if steps == 0 || steps as usize > MAX_STEPS {
            return Err(Nack::BadLength);
        }
        self.declared = steps;
        self.received = 0;
        Ok(())
    }

    /// Takes step `index`, which must be the next one expected; `leds` bounds its levels.
    pub fn push(&mut self, index: u8, step: Step, leds: usize) -> Result<(), Nack> {
        if self.received >= self.declared || index != self.received {
            return Err(Nack::OutOfOrder {
                expected: self.received,
            });
        }
        let stray = step.levels.iter().skip(leds).any(|&l| l > 0);
        if step.exposure_us == 0 || step.trigger_us > step.exposure_us || stray {
            return Err(Nack::BadStep);
        }
        self.steps[index as usize] = step;
        self.received += 1;
        Ok(())
    }

    /// The steps, if all have arrived.
    pub fn complete(&self) -> Option<&[Step]> {
        (self.declared > 0 && self.received == self.declared)
            .then(|| &self.steps[..self.declared as usize])
    }
}

/// Where a running step is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// LEDs set, waiting for them to settle.
    Settle,
    /// Exposing (the trigger pulse, if any, started with this phase).
    Exposure,
}

/// The running sequence. Each phase is timed from the instant the previous one actually
/// began, so a late wake-up never shortens a settle or an exposure.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Running {
    /// The current step.
    pub index: u8,
    /// Its phase.
    pub phase: Phase,
    /// When the current step began.
    pub started_at: u64,
    /// When its exposure began (valid in [`Phase::Exposure`]).
    pub exposure_at: u64,
    /// When the trigger pulse ends, while the line is high.
    pub trigger_off_at: Option<u64>,
}

impl Loaded {
    /// Step `index` of a completely loaded sequence.
    pub fn get(&self, index: u8) -> Option<&Step> {
        self.complete()?.get(index as usize)
    }
}
