//! `rigd leds ...`: bench tools for an LED controller: list ports, greet the controller,
//! light one LED, run a test sequence, all off.
//!
//! Every subcommand but `list` opens the controller (`--port`, default the first USB port
//! with the rig's ID 1209:0001; `--sim` starts the simulated controller instead), and turns
//! every LED off before it exits, also on Ctrl-C or SIGTERM.

use std::sync::Arc;
use std::time::Duration;

use anyhow::Context;
use rig_proto::{ControllerInfo, PROTOCOL, board};
use rig_sim::controller::SimController;

use crate::hw::leds::port::{self, PortSpec};
use crate::hw::leds::serial::{SerialLeds, SerialOptions};
use tokio::sync::broadcast;

use crate::hw::leds::{Led, LedController, LedError, LightEvent, Sequence, StepEvent};

/// The `leds` subcommands.
#[derive(Debug, clap::Subcommand)]
pub enum Command {
    /// List serial ports; the rig's controller (USB 1209:0001) is marked.
    List,
    /// Greet the controller and show what it reports.
    Hello(Target),
    /// Light one LED (until Ctrl-C, or for --secs), then turn it off.
    On {
        /// LED index, 0-15.
        led: Led,
        /// PWM level, 0-65535.
        #[arg(long, default_value_t = 65535)]
        level: u16,
        /// Seconds to keep it on; without it, until Ctrl-C.
        #[arg(long)]
        secs: Option<f64>,
        #[command(flatten)]
        target: Target,
    },
    /// Turn every LED off.
    Off(Target),
    /// Run a test sequence: each LED alone in turn, timed by the controller.
    Sequence {
        /// The LEDs, in order: a range `0-15` or a list `0,4,8`.
        #[arg(long, default_value = "0-15")]
        leds: String,
        /// PWM level, 0-65535.
        #[arg(long, default_value_t = 65535)]
        level: u16,
        /// Settle time per step, milliseconds.
        #[arg(long, default_value_t = 2.0)]
        settle_ms: f64,
        /// Exposure per step, milliseconds.
        #[arg(long, default_value_t = 20.0)]
        exposure_ms: f64,
        /// Camera-trigger pulse per step, milliseconds (0: none).
        #[arg(long, default_value_t = 1.0)]
        trigger_ms: f64,
        #[command(flatten)]
        target: Target,
    },
}

/// Which controller.
#[derive(Debug, clap::Args)]
pub struct Target {
    /// Serial port: a path (/dev/ttyACM0, /dev/rig-leds) or usb:VID:PID.
    #[arg(long, env = "RIGD_LEDS_PORT", default_value = "usb:1209:0001")]
    pub port: PortSpec,
    /// Use the simulated controller (behind a pseudo-terminal) instead of hardware.
    #[arg(long, conflicts_with = "port")]
    pub sim: bool,
}

/// Runs a `leds` subcommand.
pub fn run(command: Command) -> anyhow::Result<()> {
    if let Command::List = command {
        return list();
    }
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("starting the async runtime")?;
    runtime.block_on(async move {
        let target = match &command {
            Command::Hello(t) | Command::Off(t) => t,
            Command::On { target, .. } | Command::Sequence { target, .. } => target,
            Command::List => unreachable!(),
        };
        let (lights, _sim) = connect(target).await?;
        let work = run_on(&command, lights.clone());
        let result = tokio::select! {
            r = work => r,
            _ = shutdown_signal() => {
                eprintln!("interrupted: turning every LED off");
                Ok(())
            }
        };
        // Every path ends dark.
        let off = lights.shutdown().await;
        result?;
        off.context("turning the LEDs off")?;
        Ok(())
    })
}

async fn run_on(command: &Command, lights: Arc<dyn LedController>) -> anyhow::Result<()> {
    match *command {
        Command::List => unreachable!(),
        Command::Hello(_) => {
            let info = lights.hello().await?;
            print_info(&info);
            Ok(())
        }
        Command::Off(_) => {
            lights.all_off().await?;
            println!("every LED off");
            Ok(())
        }
        Command::On {
            led, level, secs, ..
        } => {
            let mut events = lights.events();
            lights
                .set_led(led, level)
                .await
                .with_context(|| format!("lighting LED {led}"))?;
            let hold = async {
                match secs {
                    Some(s) => {
                        println!("LED {led} on at {level} for {s} s");
                        tokio::time::sleep(Duration::from_secs_f64(s.max(0.0))).await;
                    }
                    None => {
                        println!("LED {led} on at {level}; Ctrl-C turns it off");
                        std::future::pending::<()>().await;
                    }
                }
            };
            // The controller may cut the LED (thermal limit) or the link may drop: say so.
            let fault = async {
                loop {
                    match events.recv().await {
                        Ok(LightEvent::Fault { fault, .. }) => return fault.to_string(),
                        Ok(LightEvent::Disconnected(e)) => return format!("disconnected: {e}"),
                        Ok(_) | Err(broadcast::error::RecvError::Lagged(_)) => {}
                        Err(broadcast::error::RecvError::Closed) => {
                            std::future::pending::<()>().await
                        }
                    }
                }
            };
            tokio::select! {
                () = hold => {}
                why = fault => anyhow::bail!("the controller stopped: {why}"),
            }
            lights.all_off().await?;
            println!("LED {led} off");
            Ok(())
        }
        Command::Sequence {
            ref leds,
            level,
            settle_ms,
            exposure_ms,
            trigger_ms,
            ..
        } => {
            let leds = parse_leds(leds)?;
            let ms = |m: f64| Duration::from_secs_f64(m.max(0.0) / 1000.0);
            let sequence = Sequence::one_per_led(
                leds.iter().copied(),
                level,
                ms(settle_ms),
                ms(exposure_ms),
                ms(trigger_ms),
            )?;
            run_sequence(lights.as_ref(), &sequence, &leds).await
        }
    }
}

async fn run_sequence(
    lights: &dyn LedController,
    sequence: &Sequence,
    leds: &[Led],
) -> anyhow::Result<()> {
    println!(
        "{} steps, {:.1} ms planned; times are the controller's, from the first step",
        sequence.steps().len(),
        sequence.duration().as_secs_f64() * 1e3
    );
    let mut run = lights
        .run(sequence)
        .await
        .context("starting the sequence")?;
    let mut t0 = None;
    let rel = |t0: Option<u64>, t: u64| (t - t0.unwrap_or(t)) as f64 / 1000.0;
    while let Some(event) = run.next().await {
        match event.context("during the sequence (every LED is off)")? {
            StepEvent::Started { at_us, .. } => {
                t0.get_or_insert(at_us);
            }
            StepEvent::Finished {
                index,
                exposure_at_us,
                at_us,
            } => println!(
                "step {index:2}  LED {:2}  exposure {:9.3} ms  end {:9.3} ms",
                leds[index as usize],
                rel(t0, exposure_at_us),
                rel(t0, at_us)
            ),
            StepEvent::Done {
                steps,
                at_us,
                outcome,
            } => {
                println!("{outcome}: {steps} steps in {:.3} ms", rel(t0, at_us));
                if outcome != rig_proto::Outcome::Completed {
                    anyhow::bail!("the sequence ended early: {outcome}");
                }
                return Ok(());
            }
        }
    }
    anyhow::bail!("the sequence's events stopped before it ended")
}

async fn connect(
    target: &Target,
) -> anyhow::Result<(Arc<dyn LedController>, Option<SimController>)> {
    let (spec, sim) = if target.sim {
        let sim = SimController::spawn().context("starting the simulated controller")?;
        eprintln!("simulated controller on {}", sim.path().display());
        (PortSpec::Path(sim.path().to_path_buf()), Some(sim))
    } else {
        (target.port.clone(), None)
    };
    let lights = SerialLeds::open(spec.clone(), SerialOptions::default())
        .await
        .map_err(|e| explain(e, &spec))?;
    Ok((lights, sim))
}

/// Adds what a person at the bench can do about an error.
fn explain(e: LedError, spec: &PortSpec) -> anyhow::Error {
    let hint = match &e {
        LedError::NoPort { .. } => "is the controller plugged in? `rigd leds list` shows the ports",
        LedError::NotFound { .. } => {
            "plug the controller in, or name its port with --port; `rigd leds list` shows the ports"
        }
        LedError::WrongDevice { .. } => {
            "is this the rig's LED controller, flashed with firmware/rp2040?"
        }
        LedError::Version(_) => "flash the firmware that matches this rigd (firmware/README.md)",
        _ => "",
    };
    let hint = if hint.is_empty() {
        String::new()
    } else {
        format!("\n  hint: {hint}")
    };
    anyhow::anyhow!("opening the LED controller at {spec}: {e}{hint}")
}

fn list() -> anyhow::Result<()> {
    let ports = port::list_ports()?;
    if ports.is_empty() {
        println!("no serial ports");
    }
    for p in ports {
        let usb = p
            .usb
            .map(|(v, d)| format!("usb {v:04x}:{d:04x}"))
            .unwrap_or_default();
        let mark = if p.is_rig {
            "  <- rig LED controller"
        } else {
            ""
        };
        println!("{:<20} {:<15} {}{mark}", p.path, usb, p.description);
    }
    Ok(())
}

fn print_info(info: &ControllerInfo) {
    println!("board       {}", board::name(info.board));
    println!("firmware    {}", info.firmware);
    println!("protocol    {} (this host speaks {PROTOCOL})", info.version);
    println!("LEDs        {}", info.leds);
    println!("max steps   {}", info.max_steps);
    println!("watchdog    {} ms", info.watchdog_ms);
    let limits = &info.limits[..info.leds as usize];
    let show = |l: &rig_proto::LedLimits| {
        format!(
            "{:.3} s continuous, {:.1} % duty",
            l.max_on_us as f64 / 1e6,
            l.max_duty_permille as f64 / 10.0
        )
    };
    match limits.first() {
        Some(first) if limits.iter().all(|l| l == first) => {
            println!("limits      LED 0-{}: {}", limits.len() - 1, show(first));
        }
        _ => {
            for (i, l) in limits.iter().enumerate() {
                println!("limits      LED {i}: {}", show(l));
            }
        }
    }
}

/// `0-15`, `3`, `0,4,8`, `0-3,8`.
fn parse_leds(text: &str) -> anyhow::Result<Vec<Led>> {
    let mut leds = Vec::new();
    for part in text.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        let bad =
            || anyhow::anyhow!("`{part}` is not an LED, a range like 0-15 or a list like 0,4,8");
        match part.split_once('-') {
            Some((a, b)) => {
                let (a, b): (u8, u8) = (
                    a.trim().parse().map_err(|_| bad())?,
                    b.trim().parse().map_err(|_| bad())?,
                );
                anyhow::ensure!(a <= b, "range {part} runs backwards");
                leds.extend((a..=b).map(Led::new));
            }
            None => leds.push(part.parse().map_err(|_| bad())?),
        }
    }
    anyhow::ensure!(!leds.is_empty(), "no LEDs given");
    Ok(leds)
}

/// Resolves on Ctrl-C or SIGTERM.
pub async fn shutdown_signal() {
    let ctrl_c = tokio::signal::ctrl_c();
    #[cfg(unix)]
    {
        let mut term =
            match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
                Ok(s) => s,
                Err(_) => {
                    let _ = ctrl_c.await;
                    return;
                }
            };
        tokio::select! {
            _ = ctrl_c => {}
            _ = term.recv() => {}
        }
    }
    #[cfg(not(unix))]
    let _ = ctrl_c.await;
}

#[cfg(test)]
mod tests {
    use super::parse_leds;

    #[test]
    fn led_lists() {
        assert_eq!(
            parse_leds("0-3,8").unwrap(),
            [0, 1, 2, 3, 8].map(crate::hw::leds::Led::new)
        );
        assert_eq!(parse_leds("5").unwrap(), [crate::hw::leds::Led::new(5)]);
        assert!(parse_leds("3-1").is_err());
        assert!(parse_leds("a").is_err());
        assert!(parse_leds("").is_err());
    }
}
