//! [`RppalBoard`]: a Raspberry Pi's GPIO pins through rppal, as the firmware core's board.
//!
//! LEDs are on/off outputs, or rppal's software PWM at `pwm_hz` for levels between 0 and
//! full. The pins live behind a mutex shared with the kill switch, which can force them low
//! from the panic hook or a signal while the core thread owns the board. Pins are driven
//! to their dark level when opened and when dropped.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

use rig_firmware::{LedOutputs, TriggerInput, TriggerOutput};
use rppal::gpio::{Gpio, InputPin, OutputPin};

use super::{GpioBoard, GpioConfig, KillSwitch};
use crate::hw::leds::LedError;

struct Outputs {
    leds: Vec<OutputPin>,
    trigger: Option<OutputPin>,
    active_low: bool,
    pwm_hz: f64,
}

impl Outputs {
    fn led(&mut self, led: usize, level: u16) {
        let (active_low, pwm_hz) = (self.active_low, self.pwm_hz);
        let Some(pin) = self.leds.get_mut(led) else {
            return;
        };
        let on = level > 0;
        if on && level < u16::MAX && pwm_hz > 0.0 {
            let duty = level as f64 / u16::MAX as f64;
            let duty = if active_low { 1.0 - duty } else { duty };
            if pin.set_pwm_frequency(pwm_hz, duty).is_ok() {
                return;
            }
        }
        let _ = pin.clear_pwm();
        if on != active_low {
            pin.set_high();
        } else {
            pin.set_low();
        }
    }

    fn dark(&mut self) {
        for led in 0..self.leds.len() {
            self.led(led, 0);
        }
        if let Some(t) = self.trigger.as_mut() {
            t.set_low();
        }
    }
}

struct Shared {
    outputs: Mutex<Outputs>,
    killed: AtomicBool,
}

impl KillSwitch for Shared {
    fn all_dark(&self) {
        self.killed.store(true, Ordering::SeqCst);
        // From a panic hook the mutex may be poisoned: the pins are still usable.
        let mut o = self.outputs.lock().unwrap_or_else(|e| e.into_inner());
        o.dark();
    }
}

/// The Raspberry Pi's pins as the core's board.
pub struct RppalBoard {
    shared: Arc<Shared>,
    input: Option<InputPin>,
}

impl RppalBoard {
    /// Claims the pins `config` names (outputs dark, the input with its pull-down).
    pub fn open(config: &GpioConfig) -> Result<RppalBoard, LedError> {
        let fail = |e: rppal::gpio::Error| LedError::NoPort {
            path: "/dev/gpiomem".into(),
            reason: format!("{e} (is this a Raspberry Pi, and is the user in group gpio?)"),
        };
        let gpio = Gpio::new().map_err(fail)?;
        let dark = |pin: u8, active_low: bool| -> Result<OutputPin, LedError> {
            let p = gpio.get(pin).map_err(fail)?;
            Ok(if active_low {
                p.into_output_high()
            } else {
                p.into_output_low()
            })
        };
        let mut leds = Vec::new();
        for &pin in &config.leds {
            leds.push(dark(pin, config.active_low)?);
        }
        let trigger = config.trigger.map(|p| dark(p, false)).transpose()?;
        let input = config
            .input
            .map(|p| gpio.get(p).map(|p| p.into_input_pulldown()).map_err(fail))
            .transpose()?;
        Ok(RppalBoard {
            shared: Arc::new(Shared {
                outputs: Mutex::new(Outputs {
                    leds,
                    trigger,
                    active_low: config.active_low,
                    pwm_hz: config.pwm_hz,
                }),
                killed: AtomicBool::new(false),
            }),
            input,
        })
    }
}

impl LedOutputs for RppalBoard {
    fn set_level(&mut self, led: usize, level: u16) {
        let level = if self.shared.killed.load(Ordering::SeqCst) {
            0
        } else {
            level
        };
        self.shared
            .outputs
            .lock()
            .expect("gpio pins")
            .led(led, level);
    }
}

impl TriggerOutput for RppalBoard {
    fn set_trigger(&mut self, high: bool) {
        let high = high && !self.shared.killed.load(Ordering::SeqCst);
        if let Some(t) = self
            .shared
            .outputs
            .lock()
            .expect("gpio pins")
            .trigger
            .as_mut()
        {
            if high {
                t.set_high();
            } else {
                t.set_low();
            }
        }
    }
}

impl TriggerInput for RppalBoard {
    fn trigger_input(&mut self) -> bool {
        self.input.as_ref().is_some_and(|p| p.is_high())
    }
}

impl GpioBoard for RppalBoard {
    fn kill_switch(&self) -> Arc<dyn KillSwitch> {
        self.shared.clone()
    }
}

impl Drop for RppalBoard {
    fn drop(&mut self) {
        self.shared.all_dark();
    }
}
