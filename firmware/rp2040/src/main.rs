//! LED-controller firmware for a Raspberry Pi Pico (RP2040): the `rig-firmware` core behind
//! USB CDC-ACM serial, 16 LEDs on the PWM slices, a camera trigger output, a robot trigger
//! input and the chip's watchdog.
//!
//! # Pin map
//!
//! | GPIO | Pico pin | function |
//! |---|---|---|
//! | GPIO0..=GPIO15 | 1, 2, 4, 5, 6, 7, 9, 10, 11, 12, 14, 15, 16, 17, 19, 20 | LED 0..=15 PWM (GPIO *n* drives LED *n*: slice *n*/2, channel A for even *n*, B for odd) |
//! | GPIO16 | 21 | camera trigger output, active high (3.3 V; buffer it for a 5 V or opto input) |
//! | GPIO17 | 22 | robot trigger input, pulled down; high = asserted (through an optocoupler) |
//! | GPIO25 | — | on-board LED: on while the USB link is configured |
//!
//! Each LED pin drives the gate of a constant-current LED driver (or a logic-level MOSFET)
//! and is low at reset, so an unconfigured or resetting board leaves every LED dark. PWM
//! runs at 125 MHz / 65535 = 1.9 kHz; level 65535 is steadily on (no PWM ripple), which
//! exposures shorter than a few PWM periods should use.
//!
//! # Tasks
//! - `usb`: the USB device. `usb_rx`/`usb_tx`: CDC-ACM packets to and from two pipes.
//! - `input`: waits for edges on the robot's line.
//! - `main`: owns the [`Controller`], feeds it bytes, polls it at its deadlines (at least
//!   every 50 ms) and feeds the hardware watchdog, which resets the chip (LEDs off) if this
//!   loop ever stalls for 500 ms.

#![no_std]
#![no_main]

use core::sync::atomic::{AtomicBool, Ordering};

use embassy_executor::Spawner;
use embassy_futures::select::select3;
use embassy_rp::bind_interrupts;
use embassy_rp::gpio::{Input, Level, Output, Pull};
use embassy_rp::peripherals::USB;
use embassy_rp::pwm::{self, Pwm};
use embassy_rp::usb::{Driver, InterruptHandler};
use embassy_rp::watchdog::Watchdog;
use embassy_sync::blocking_mutex::raw::CriticalSectionRawMutex;
use embassy_sync::pipe::Pipe;
use embassy_sync::signal::Signal;
use embassy_time::{Duration, Instant, Timer};
use embassy_usb::class::cdc_acm::{CdcAcmClass, Receiver, Sender, State};
use embassy_usb::{Builder, UsbDevice};
use panic_halt as _;
use rig_firmware::rig_proto::{MAX_LEDS, board};
use rig_firmware::{Config, Controller, LedOutputs, Outbox, TriggerInput, TriggerOutput};
use static_cell::StaticCell;

/// pid.codes' test VID:PID. A production rig needs its own PID (see firmware/README.md).
const USB_VID: u16 = 0x1209;
const USB_PID: u16 = 0x0001;

/// PWM counter wrap: a compare of `TOP + 1` = 65535 is always high.
const TOP: u16 = 0xfffe;

bind_interrupts!(struct Irqs {
    USBCTRL_IRQ => InterruptHandler<USB>;
});

type UsbDriver = Driver<'static, USB>;

/// Host -> core bytes.
static RX: Pipe<CriticalSectionRawMutex, 512> = Pipe::new();
/// Core -> host frames.
static TX: Pipe<CriticalSectionRawMutex, 2048> = Pipe::new();
static INPUT_HIGH: AtomicBool = AtomicBool::new(false);
static INPUT_EDGE: Signal<CriticalSectionRawMutex, ()> = Signal::new();

/// The 8 PWM slices and the trigger pin, as the core's hardware traits.
struct Pico {
    slices: [Pwm<'static>; 8],
    configs: [pwm::Config; 8],
    trigger: Output<'static>,
}

impl LedOutputs for Pico {
    fn set_level(&mut self, led: usize, level: u16) {
        let Some(config) = self.configs.get_mut(led / 2) else {
            return;
        };
        if led.is_multiple_of(2) {
            config.compare_a = level;
        } else {
            config.compare_b = level;
        }
        self.slices[led / 2].set_config(config);
    }
}

impl TriggerOutput for Pico {
    fn set_trigger(&mut self, high: bool) {
        self.trigger
            .set_level(if high { Level::High } else { Level::Low });
    }
}

impl TriggerInput for Pico {
    fn trigger_input(&mut self) -> bool {
        INPUT_HIGH.load(Ordering::Relaxed)
    }
}

/// Frames go into the TX pipe whole or not at all (the host sees the gap).
struct UsbOutbox;

impl Outbox for UsbOutbox {
    fn send(&mut self, frame: &[u8]) {
        if TX.free_capacity() >= frame.len() {
            let _ = TX.try_write(frame);
        }
    }
}

fn now_us() -> u64 {
    Instant::now().as_micros()
}

#[embassy_executor::task]
async fn usb(mut device: UsbDevice<'static, UsbDriver>) -> ! {
    device.run().await
}

#[embassy_executor::task]
async fn usb_rx(mut rx: Receiver<'static, UsbDriver>, mut led: Output<'static>) -> ! {
    let mut buf = [0u8; 64];
    loop {
        led.set_low();
        rx.wait_connection().await;
        led.set_high();
        while let Ok(n) = rx.read_packet(&mut buf).await {
            RX.write_all(&buf[..n]).await;
        }
    }
}

#[embassy_executor::task]
async fn usb_tx(mut tx: Sender<'static, UsbDriver>) -> ! {
    // At most 63 bytes a packet: every packet is short, so no zero-length packet is needed
    // to end a transfer.
    let mut buf = [0u8; 63];
    loop {
        tx.wait_connection().await;
        loop {
            let n = TX.read(&mut buf).await;
            if tx.write_packet(&buf[..n]).await.is_err() {
                break;
            }
        }
    }
}

#[embassy_executor::task]
async fn input(mut pin: Input<'static>) -> ! {
    loop {
        INPUT_HIGH.store(pin.is_high(), Ordering::Relaxed);
        INPUT_EDGE.signal(());
        pin.wait_for_any_edge().await;
    }
}

#[embassy_executor::main(
    executor = "embassy_rp::executor::Executor",
    entry = "cortex_m_rt::entry"
)]
async fn main(spawner: Spawner) {
    let p = embassy_rp::init(Default::default());

    // LEDs first, all dark.
    let mut c = pwm::Config::default();
    c.top = TOP;
    let configs: [pwm::Config; 8] = core::array::from_fn(|_| c.clone());
    let slices = [
        Pwm::new_output_ab(p.PWM_SLICE0, p.PIN_0, p.PIN_1, c.clone()),
        Pwm::new_output_ab(p.PWM_SLICE1, p.PIN_2, p.PIN_3, c.clone()),
        Pwm::new_output_ab(p.PWM_SLICE2, p.PIN_4, p.PIN_5, c.clone()),
        Pwm::new_output_ab(p.PWM_SLICE3, p.PIN_6, p.PIN_7, c.clone()),
        Pwm::new_output_ab(p.PWM_SLICE4, p.PIN_8, p.PIN_9, c.clone()),
        Pwm::new_output_ab(p.PWM_SLICE5, p.PIN_10, p.PIN_11, c.clone()),
        Pwm::new_output_ab(p.PWM_SLICE6, p.PIN_12, p.PIN_13, c.clone()),
        Pwm::new_output_ab(p.PWM_SLICE7, p.PIN_14, p.PIN_15, c.clone()),
    ];
    let trigger = Output::new(p.PIN_16, Level::Low);
    let robot = Input::new(p.PIN_17, Pull::Down);
    INPUT_HIGH.store(robot.is_high(), Ordering::Relaxed);
    let link_led = Output::new(p.PIN_25, Level::Low);

    let mut watchdog = Watchdog::new(p.WATCHDOG);
    watchdog.pause_on_debug(true);
    watchdog.start(Duration::from_millis(500));

    // USB CDC-ACM.
    let mut usb_config = embassy_usb::Config::new(USB_VID, USB_PID);
    usb_config.manufacturer = Some("rig");
    usb_config.product = Some("rig LED controller");
    usb_config.serial_number = Some("rig-leds-0");
    usb_config.max_power = 100;
    static CONFIG_DESC: StaticCell<[u8; 256]> = StaticCell::new();
    static BOS_DESC: StaticCell<[u8; 256]> = StaticCell::new();
    static CONTROL_BUF: StaticCell<[u8; 64]> = StaticCell::new();
    static CDC_STATE: StaticCell<State> = StaticCell::new();
    let mut builder = Builder::new(
        Driver::new(p.USB, Irqs),
        usb_config,
        CONFIG_DESC.init([0; 256]),
        BOS_DESC.init([0; 256]),
        &mut [],
        CONTROL_BUF.init([0; 64]),
    );
    let class = CdcAcmClass::new(&mut builder, CDC_STATE.init(State::new()), 64);
    let (tx, rx) = class.split();
    let device = builder.build();

    spawner.spawn(usb(device).unwrap());
    spawner.spawn(usb_rx(rx, link_led).unwrap());
    spawner.spawn(usb_tx(tx).unwrap());
    spawner.spawn(input(robot).unwrap());

    let board = Pico {
        slices,
        configs,
        trigger,
    };
    let mut ctl = Controller::new(
        board,
        Config::new(board::RP2040_PICO, MAX_LEDS as u8),
        now_us(),
    );
    let mut out = UsbOutbox;
    let mut buf = [0u8; 64];
    loop {
        watchdog.feed(Duration::from_millis(500));
        let now = now_us();
        let wake = ctl
            .poll(now, &mut out)
            .unwrap_or(u64::MAX)
            .min(now + 50_000);
        let woke = select3(
            RX.read(&mut buf),
            Timer::at(Instant::from_micros(wake)),
            INPUT_EDGE.wait(),
        )
        .await;
        if let embassy_futures::select::Either3::First(n) = woke {
            ctl.receive(&buf[..n], now_us(), &mut out);
        }
    }
}
