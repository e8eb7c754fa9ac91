//! The GPIO light backend's logic on the host, with fake pins behind the same traits the
//! Raspberry Pi's pins implement: the firmware core on a host thread, reached through the
//! serial backend; sequences, thermal limits, the watchdog, all off on drop and on kill.
//! Real time; only orderings and bounds the core guarantees are asserted.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use rig_firmware::{LedOutputs, TriggerInput, TriggerOutput};
use rigd::hw::leds::gpio::{BOARD_ID, GpioBoard, GpioConfig, GpioLeds, KillSwitch};
use rigd::hw::leds::serial::SerialOptions;
use rigd::hw::leds::{LedController, LightEvent, Sequence};

const MS: Duration = Duration::from_millis(1);

#[derive(Default)]
struct Pins {
    levels: [u16; 16],
    trigger: bool,
    /// (LED, level) at each rising trigger edge.
    pulses: Vec<Vec<u16>>,
    killed: bool,
}

/// Fake pins: what the core drives, recorded.
#[derive(Clone, Default)]
struct FakeBoard(Arc<Mutex<Pins>>, Arc<AtomicBool>);

impl LedOutputs for FakeBoard {
    fn set_level(&mut self, led: usize, level: u16) {
        let mut p = self.0.lock().unwrap();
        p.levels[led] = if p.killed { 0 } else { level };
    }
}
impl TriggerOutput for FakeBoard {
    fn set_trigger(&mut self, high: bool) {
        let mut p = self.0.lock().unwrap();
        let high = high && !p.killed;
        if high && !p.trigger {
            let lit = p.levels.to_vec();
            p.pulses.push(lit);
        }
        p.trigger = high;
    }
}
impl TriggerInput for FakeBoard {
    fn trigger_input(&mut self) -> bool {
        self.1.load(Ordering::SeqCst)
    }
}
impl KillSwitch for FakeBoard {
    fn all_dark(&self) {
        let mut p = self.0.lock().unwrap();
        p.killed = true;
        p.levels = [0; 16];
        p.trigger = false;
    }
}
impl GpioBoard for FakeBoard {
    fn kill_switch(&self) -> Arc<dyn KillSwitch> {
        Arc::new(self.clone())
    }
}

impl FakeBoard {
    fn lit(&self) -> Vec<usize> {
        let p = self.0.lock().unwrap();
        (0..16).filter(|&i| p.levels[i] > 0).collect()
    }
}

fn patient() -> SerialOptions {
    SerialOptions {
        ack_timeout: 500 * MS,
        retries: 5,
        ..SerialOptions::default()
    }
}

async fn open(config: GpioConfig, options: SerialOptions) -> (Arc<GpioLeds>, FakeBoard) {
    let board = FakeBoard::default();
    let lights = GpioLeds::open_with(board.clone(), &config, options)
        .await
        .unwrap();
    (lights, board)
}

async fn eventually(what: &str, within: Duration, f: impl Fn() -> bool) {
    let end = Instant::now() + within;
    while !f() {
        assert!(Instant::now() < end, "{what}: not within {within:?}");
        tokio::time::sleep(2 * MS).await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_core_answers_for_the_pins_and_lights_what_it_is_told() {
    let config = GpioConfig {
        leds: vec![4, 5, 6, 12, 13, 17, 18, 19],
        ..GpioConfig::default()
    };
    let (lights, board) = open(config, patient()).await;
    let info = lights.info().unwrap();
    assert_eq!((info.board, info.leds), (BOARD_ID, 8));
    lights
        .set_led(rig_proto::Led::new(3), 40_000)
        .await
        .unwrap();
    assert_eq!(board.lit(), vec![3]);
    assert_eq!(board.0.lock().unwrap().levels[3], 40_000);
    // LEDs past the map are refused by the core.
    assert!(lights.set_led(rig_proto::Led::new(8), 1).await.is_err());
    lights.all_off().await.unwrap();
    assert!(board.lit().is_empty());
    // The robot's input pin reaches the events.
    let mut events = lights.events();
    board.1.store(true, Ordering::SeqCst);
    let e = tokio::time::timeout(Duration::from_secs(2), async {
        loop {
            if let Ok(LightEvent::TriggerInput { high, .. }) = events.recv().await {
                return high;
            }
        }
    })
    .await
    .unwrap();
    assert!(e);
    lights.shutdown().await.unwrap();
    assert!(board.lit().is_empty());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_sequence_lights_each_led_alone_at_each_trigger_pulse() {
    let (lights, board) = open(GpioConfig::default(), patient()).await;
    let seq =
        Sequence::one_per_led(rigd::hw::leds::Led::first(16), 30_000, 2 * MS, 5 * MS, MS).unwrap();
    let t = Instant::now();
    let events = lights.run(&seq).await.unwrap().finish().await.unwrap();
    let took = t.elapsed();
    assert_eq!(events.len(), 16 * 2 + 1);
    let pulses = board.0.lock().unwrap().pulses.clone();
    assert_eq!(pulses.len(), 16);
    for (i, levels) in pulses.iter().enumerate() {
        let lit: Vec<usize> = (0..16).filter(|&j| levels[j] > 0).collect();
        assert_eq!(lit, vec![i], "pulse {i}");
        assert_eq!(levels[i], 30_000);
    }
    // Host-timed, but never shorter than planned.
    assert!(took >= seq.duration(), "{took:?} < {:?}", seq.duration());
    assert!(board.lit().is_empty());
    assert!(!board.0.lock().unwrap().trigger);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_thermal_limit_turns_a_held_led_off() {
    let config = GpioConfig {
        max_on_ms: 150,
        ..GpioConfig::default()
    };
    let (lights, board) = open(config, patient()).await;
    let mut events = lights.events();
    let t = Instant::now();
    lights.set_led(rig_proto::Led::new(2), 65535).await.unwrap();
    eventually(
        "LED 2 off by the on-time limit",
        Duration::from_secs(3),
        || board.lit().is_empty(),
    )
    .await;
    assert!(t.elapsed() >= 150 * MS);
    let fault = tokio::time::timeout(Duration::from_secs(2), async {
        loop {
            if let Ok(LightEvent::Fault { fault, .. }) = events.recv().await {
                return fault;
            }
        }
    })
    .await
    .unwrap();
    assert_eq!(
        fault,
        rig_proto::Fault::OnTime {
            led: rig_proto::Led::new(2)
        }
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_watchdog_turns_everything_off_when_the_daemon_goes_quiet() {
    let options = SerialOptions {
        keepalive: None,
        watchdog: Some(100 * MS),
        ..patient()
    };
    let (lights, board) = open(GpioConfig::default(), options).await;
    let t = Instant::now();
    lights.set_led(rig_proto::Led::new(5), 65535).await.unwrap();
    assert_eq!(board.lit(), vec![5]);
    eventually("watchdog", Duration::from_secs(3), || {
        board.lit().is_empty()
    })
    .await;
    assert!(t.elapsed() >= 100 * MS);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn dropping_the_last_handle_or_killing_leaves_every_pin_dark() {
    let (lights, board) = open(GpioConfig::default(), patient()).await;
    lights.set_led(rig_proto::Led::new(0), 65535).await.unwrap();
    lights
        .set_led(rig_proto::Led::new(15), 65535)
        .await
        .unwrap();
    assert_eq!(board.lit(), vec![0, 15]);
    drop(lights);
    assert!(board.lit().is_empty(), "dark as soon as the handle is gone");

    let (lights, board) = open(GpioConfig::default(), patient()).await;
    lights.set_led(rig_proto::Led::new(7), 65535).await.unwrap();
    lights.kill();
    assert!(board.lit().is_empty());
    // Held dark: the core may still think the LED is on, the pin stays low.
    let _ = lights.set_led(rig_proto::Led::new(8), 65535).await;
    assert!(board.lit().is_empty());
}

#[test]
fn pin_maps_are_checked() {
    assert!(GpioConfig::default().check().is_ok());
    for (config, what) in [
        (
            GpioConfig {
                leds: vec![],
                ..GpioConfig::default()
            },
            "0 LEDs",
        ),
        (
            GpioConfig {
                leds: (0..17).collect(),
                trigger: None,
                input: None,
                ..GpioConfig::default()
            },
            "17 LEDs",
        ),
        (
            GpioConfig {
                leds: vec![4, 16],
                ..GpioConfig::default()
            },
            "BCM 16 is used twice",
        ),
        (
            GpioConfig {
                leds: vec![4, 30],
                ..GpioConfig::default()
            },
            "BCM 30",
        ),
        (
            GpioConfig {
                pwm_hz: 0.5,
                ..GpioConfig::default()
            },
            "pwm_hz",
        ),
    ] {
        let e = config.check().unwrap_err().to_string();
        assert!(e.contains(what), "{e}");
    }
    let parsed: GpioConfig = toml::from_str("leds = [4, 5, 6]\ntrigger = 16\n").unwrap();
    assert_eq!(
        (parsed.leds.len(), parsed.trigger, parsed.input),
        (3, Some(16), None)
    );
    assert!(toml::from_str::<GpioConfig>("leds = [4]\npins = 3\n").is_err());
}
