//! What the simulated camera asks of the simulated LED controller: which LEDs are lit, and
//! how brightly, at this instant.

/// PWM level of every LED right now (0 = off, 65535 = full), index = LED number.
///
/// The simulated LED controller implements this from the firmware core's state; the
/// simulated camera reads it when triggered, so a wrong sequence gives wrong images, as on
/// the real rig.
pub trait LedPanel: Send + Sync {
    /// The current level of each LED.
    fn levels(&self) -> Vec<u16>;
}

/// A panel whose levels are set by hand (tests, direct renders).
#[derive(Debug, Default)]
pub struct FixedPanel(pub std::sync::Mutex<Vec<u16>>);

impl FixedPanel {
    /// A panel of `n` LEDs, all off.
    pub fn new(n: usize) -> Self {
        FixedPanel(std::sync::Mutex::new(vec![0; n]))
    }

    /// Sets every LED's level.
    pub fn set(&self, levels: &[u16]) {
        *self.0.lock().expect("panel lock") = levels.to_vec();
    }
}

impl LedPanel for FixedPanel {
    fn levels(&self) -> Vec<u16> {
        self.0.lock().expect("panel lock").clone()
    }
}
