//! A panic anywhere in the process forces every GPIO board dark before the panic message
//! (its own binary: the panic hook is process-wide).

use std::sync::{Arc, Mutex};
use std::time::Duration;

use rig_firmware::{LedOutputs, TriggerInput, TriggerOutput};
use rigd::hw::leds::LedController;
use rigd::hw::leds::gpio::{GpioBoard, GpioConfig, GpioLeds, KillSwitch};
use rigd::hw::leds::serial::SerialOptions;

#[derive(Clone, Default)]
struct Board(Arc<Mutex<([u16; 16], bool)>>);

impl LedOutputs for Board {
    fn set_level(&mut self, led: usize, level: u16) {
        let mut b = self.0.lock().unwrap();
        b.0[led] = if b.1 { 0 } else { level };
    }
}
impl TriggerOutput for Board {
    fn set_trigger(&mut self, _high: bool) {}
}
impl TriggerInput for Board {
    fn trigger_input(&mut self) -> bool {
        false
    }
}
impl KillSwitch for Board {
    fn all_dark(&self) {
        let mut b = self.0.lock().unwrap_or_else(|e| e.into_inner());
        b.1 = true;
        b.0 = [0; 16];
    }
}
impl GpioBoard for Board {
    fn kill_switch(&self) -> Arc<dyn KillSwitch> {
        Arc::new(self.clone())
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_panic_on_another_thread_darkens_the_leds() {
    let board = Board::default();
    let options = SerialOptions {
        ack_timeout: Duration::from_millis(500),
        retries: 5,
        ..SerialOptions::default()
    };
    let lights = GpioLeds::open_with(board.clone(), &GpioConfig::default(), options)
        .await
        .unwrap();
    lights.set_led(rig_proto::Led::new(4), 65535).await.unwrap();
    assert_eq!(board.0.lock().unwrap().0[4], 65535);
    let r = std::thread::spawn(|| panic!("something else broke")).join();
    assert!(r.is_err());
    assert!(board.0.lock().unwrap().0.iter().all(|&l| l == 0));
    // And it stays dark.
    let _ = lights.set_led(rig_proto::Led::new(4), 65535).await;
    assert_eq!(board.0.lock().unwrap().0[4], 0);
}
