//! The serial LED backend against the simulated controller over a real pty: sequences,
//! corrupted frames, a disconnect mid-sequence, the controller's watchdog, shutdown.
//! Real time; only orderings and lower bounds the controller guarantees are asserted.

use std::sync::Arc;
use std::time::{Duration, Instant};

use rig_proto::{Fault, Outcome};
use rig_sim::controller::{Config, SimController};
use rigd::hw::leds::port::PortSpec;
use rigd::hw::leds::serial::{SerialLeds, SerialOptions};
use rigd::hw::leds::{Health, LedController, LedError, LightEvent, Sequence, StepEvent};

const MS: Duration = Duration::from_millis(1);

async fn open(sim: &SimController, options: SerialOptions) -> Arc<dyn LedController> {
    SerialLeds::open(PortSpec::Path(sim.path().into()), options)
        .await
        .expect("open the simulated controller")
}

fn sixteen(settle: Duration, exposure: Duration, trigger: Duration) -> Sequence {
    Sequence::one_per_led(
        rigd::hw::leds::Led::first(16),
        30_000,
        settle,
        exposure,
        trigger,
    )
    .unwrap()
}

/// The default timing with more patience per answer, for loaded CI machines.
fn patient() -> SerialOptions {
    SerialOptions {
        ack_timeout: 500 * MS,
        retries: 5,
        ..SerialOptions::default()
    }
}

/// Waits until every LED of `sim` is off, then checks it stays so for 400 ms (longer than
/// the steps in these tests, so a glimpse between two steps does not count).
async fn goes_dark(sim: &SimController, what: &str, within: Duration) {
    eventually(what, within, || sim.lit().is_empty()).await;
    tokio::time::sleep(400 * MS).await;
    assert!(sim.lit().is_empty(), "{what}: lit again");
}

/// Waits (real time) until `f` holds.
async fn eventually(what: &str, within: Duration, f: impl Fn() -> bool) {
    let end = Instant::now() + within;
    while !f() {
        assert!(Instant::now() < end, "{what}: not within {within:?}");
        tokio::time::sleep(5 * MS).await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_sixteen_step_sequence_arrives_in_order_with_plausible_timestamps() {
    let sim = SimController::spawn().unwrap();
    let pulses = sim.pulses();
    let lights = open(&sim, patient()).await;
    let (settle, exposure, trigger) = (MS, 3 * MS, MS / 2);
    let events = lights
        .run(&sixteen(settle, exposure, trigger))
        .await
        .unwrap()
        .finish()
        .await
        .unwrap();

    assert_eq!(events.len(), 2 * 16 + 1);
    let mut last_end = 0;
    let mut exposures = Vec::new();
    for (k, pair) in events[..32].chunks(2).enumerate() {
        let StepEvent::Started {
            index,
            at_us: start,
        } = pair[0]
        else {
            panic!("{pair:?}")
        };
        let StepEvent::Finished {
            index: i2,
            exposure_at_us,
            at_us: end,
        } = pair[1]
        else {
            panic!("{pair:?}")
        };
        assert_eq!((index as usize, i2 as usize), (k, k));
        // The controller never cuts a phase short and steps follow each other.
        assert!(start >= last_end);
        assert!(exposure_at_us - start >= settle.as_micros() as u64);
        assert!(end - exposure_at_us >= exposure.as_micros() as u64);
        last_end = end;
        exposures.push(exposure_at_us);
    }
    assert_eq!(
        events[32],
        StepEvent::Done {
            steps: 16,
            at_us: last_end,
            outcome: Outcome::Completed
        }
    );
    // The camera saw one pulse per step, at the exposure's start, with only that LED lit.
    let pulses: Vec<_> = pulses.try_iter().collect();
    assert_eq!(pulses.len(), 16);
    for (k, p) in pulses.iter().enumerate() {
        assert_eq!((p.step as usize, p.at_us), (k, exposures[k]));
        let lit: Vec<usize> = (0..16).filter(|&l| p.levels[l] > 0).collect();
        assert_eq!(lit, vec![k]);
    }
    assert!(sim.lit().is_empty());
    lights.shutdown().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_corrupted_command_is_retried_transparently() {
    let sim = SimController::spawn().unwrap();
    let lights = open(&sim, patient()).await;
    let mut events = lights.events();
    sim.corrupt_inbound();
    lights
        .set_led(rig_proto::Led::new(2), 100)
        .await
        .expect("the retry gets through");
    assert_eq!(sim.lit(), vec![2]);
    // The controller said it saw a bad frame.
    let fault = tokio::time::timeout(Duration::from_secs(1), async {
        loop {
            if let Ok(LightEvent::Fault { fault, .. }) = events.recv().await {
                return fault;
            }
        }
    })
    .await
    .unwrap();
    assert_eq!(fault, Fault::BadFrame);
    // A lost answer is retried too: the controller answers the repeat without acting twice.
    sim.corrupt_outbound();
    lights
        .set_led(rig_proto::Led::new(3), 100)
        .await
        .expect("the retry gets the answer");
    assert_eq!(sim.lit(), vec![2, 3]);
    lights.shutdown().await.unwrap();
    assert!(sim.lit().is_empty());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_corrupted_frame_mid_sequence_aborts_it_dark_and_the_link_survives() {
    let sim = SimController::spawn().unwrap();
    let lights = open(&sim, patient()).await;
    let mut run = lights.run(&sixteen(MS, 20 * MS, MS)).await.unwrap();
    loop {
        match run.next().await.unwrap().unwrap() {
            StepEvent::Started { index: 3, .. } => break,
            _ => continue,
        }
    }
    sim.corrupt_outbound(); // Finished(3) will not decode
    let err = loop {
        match run.next().await {
            Some(Ok(StepEvent::Done { .. })) => panic!("the lost frame went unnoticed"),
            Some(Ok(_)) => continue,
            Some(Err(e)) => break e,
            None => panic!("the run ended without an error"),
        }
    };
    assert!(matches!(err, LedError::LostFrames(_)), "{err}");
    assert!(err.to_string().contains("lost controller frames"), "{err}");
    goes_dark(
        &sim,
        "LEDs off after the lost frame",
        Duration::from_secs(1),
    )
    .await;
    assert!(run.next().await.is_none());
    assert!(lights.health().borrow().is_connected());
    // The link is fine: the next sequence runs through.
    let events = lights
        .run(&sixteen(MS, 2 * MS, MS))
        .await
        .unwrap()
        .finish()
        .await
        .unwrap();
    assert_eq!(events.len(), 33);
    lights.shutdown().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_disconnect_mid_sequence_is_survived() {
    let sim = SimController::spawn().unwrap();
    let lights = open(&sim, patient()).await;
    let mut health = lights.health();
    // 16 x 200 ms: the sequence would light LEDs for 3.2 s.
    let mut run = lights.run(&sixteen(MS, 200 * MS, MS)).await.unwrap();
    loop {
        if let StepEvent::Started { index: 1, .. } = run.next().await.unwrap().unwrap() {
            break;
        }
    }
    let unplugged = Instant::now();
    sim.disconnect();
    let err = loop {
        match run.next().await {
            Some(Ok(_)) => continue,
            Some(Err(e)) => break e,
            None => panic!("the run ended without an error"),
        }
    };
    assert!(matches!(err, LedError::Disconnected(_)), "{err}");
    health
        .wait_for(|h| matches!(h, Health::Disconnected(_)))
        .await
        .unwrap();
    // Commands fail at once with a clear error.
    let e = lights.set_led(rig_proto::Led::new(0), 1).await.unwrap_err();
    assert!(e.to_string().contains("disconnected"), "{e}");
    // The controller's watchdog (1 s) turns the LEDs off long before the sequence would end.
    goes_dark(
        &sim,
        "LEDs off after the disconnect",
        Duration::from_secs(3),
    )
    .await;
    assert!(unplugged.elapsed() < Duration::from_millis(3000));
    sim.reconnect().unwrap();
    tokio::time::timeout(
        Duration::from_secs(5),
        health.wait_for(Health::is_connected),
    )
    .await
    .expect("reconnects")
    .unwrap();
    let events = lights
        .run(&sixteen(MS, 2 * MS, MS))
        .await
        .unwrap()
        .finish()
        .await
        .unwrap();
    assert_eq!(events.len(), 33);
    assert!(sim.lit().is_empty());
    lights.shutdown().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_watchdog_turns_the_leds_off_when_the_host_goes_quiet() {
    let mut config = Config::new(rig_proto::board::SIMULATOR, 16);
    config.watchdog_ms = 60_000;
    let sim = SimController::spawn_with(config).unwrap();
    // With keep-alive pings the LED stays lit through several watchdog periods (the
    // margin, 600 ms against 50 ms pings, is for loaded CI machines).
    let options = SerialOptions {
        watchdog: Some(600 * MS),
        keepalive: Some(50 * MS),
        ..patient()
    };
    let lights = open(&sim, options).await;
    lights.set_led(rig_proto::Led::new(5), 1000).await.unwrap();
    tokio::time::sleep(Duration::from_millis(2000)).await;
    assert_eq!(sim.lit(), vec![5]);
    lights.shutdown().await.unwrap();
    assert!(sim.lit().is_empty());

    // Without them, the controller turns it off and says why.
    let options = SerialOptions {
        watchdog: Some(200 * MS),
        keepalive: None,
        ..patient()
    };
    let lights = open(&sim, options).await;
    let mut events = lights.events();
    lights.set_led(rig_proto::Led::new(5), 1000).await.unwrap();
    assert_eq!(sim.lit(), vec![5]);
    goes_dark(&sim, "watchdog", Duration::from_secs(2)).await;
    let fault = tokio::time::timeout(Duration::from_secs(2), async {
        loop {
            if let Ok(LightEvent::Fault { fault, .. }) = events.recv().await {
                return fault;
            }
        }
    })
    .await
    .expect("the fault is reported");
    assert_eq!(fault, Fault::Watchdog);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn dropping_the_last_handle_turns_everything_off() {
    let mut config = Config::new(rig_proto::board::SIMULATOR, 16);
    config.watchdog_ms = 60_000;
    let sim = SimController::spawn_with(config).unwrap();
    let options = SerialOptions {
        watchdog: None,
        ..patient()
    };
    let lights = open(&sim, options).await;
    lights.set_led(rig_proto::Led::new(7), 1).await.unwrap();
    drop(lights);
    // Well before the 60 s watchdog.
    goes_dark(&sim, "LEDs off after drop", Duration::from_secs(2)).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn trigger_input_edges_and_refusals_reach_the_host() {
    let sim = SimController::spawn().unwrap();
    let lights = open(&sim, patient()).await;
    let mut events = lights.events();
    sim.set_trigger_input(true);
    let edge = tokio::time::timeout(Duration::from_secs(1), async {
        loop {
            if let Ok(LightEvent::TriggerInput { high, .. }) = events.recv().await {
                return high;
            }
        }
    })
    .await
    .unwrap();
    assert!(edge);
    let e = lights
        .set_led(rig_proto::Led::new(16), 1)
        .await
        .unwrap_err();
    assert!(e.to_string().contains("no LED 16"), "{e}");
    assert!(Sequence::one_per_led([rigd::hw::leds::Led::new(0)], 1, MS, MS, 2 * MS).is_err());
    lights.shutdown().await.unwrap();
    assert!(matches!(
        lights.set_led(rig_proto::Led::new(0), 1).await,
        Err(LedError::Closed)
    ));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_run_dropped_mid_sequence_and_all_off_now_leave_everything_dark() {
    let sim = SimController::spawn().unwrap();
    let lights = open(&sim, patient()).await;
    // 16 x 300 ms, pinged all along: only the drop can turn the LEDs off early.
    let mut run = lights.run(&sixteen(MS, 300 * MS, MS)).await.unwrap();
    assert!(matches!(
        run.next().await,
        Some(Ok(StepEvent::Started { index: 0, .. }))
    ));
    assert_eq!(sim.lit(), vec![0]);
    drop(run);
    goes_dark(
        &sim,
        "LEDs off after the run was dropped",
        Duration::from_secs(2),
    )
    .await;
    // A guard's Drop calls all_off_now, which cannot wait.
    lights.set_led(rig_proto::Led::new(4), 9).await.unwrap();
    lights.all_off_now();
    goes_dark(&sim, "LEDs off after all_off_now", Duration::from_secs(2)).await;
    // And the link is still good.
    let events = lights
        .run(&sixteen(MS, 2 * MS, MS))
        .await
        .unwrap()
        .finish()
        .await
        .unwrap();
    assert_eq!(events.len(), 33);
    lights.shutdown().await.unwrap();
}
