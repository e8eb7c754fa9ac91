//! Opening the hardware a configuration names: the LED controller (serial or GPIO) and the
//! camera (GenICam or V4L2), each behind its cargo feature; without it, a message naming the
//! feature.

use std::sync::Arc;

use anyhow::Context as _;

use crate::config::{CameraSpec, Config};
use crate::hw::camera::Camera;
use crate::hw::leds::LedController;
use crate::hw::leds::port::PortSpec;
use crate::hw::leds::serial::{SerialLeds, SerialOptions};

/// Opens the LED controller at `port` through the serial backend.
pub(super) async fn open_serial(
    port: &PortSpec,
    label: &str,
) -> anyhow::Result<Arc<dyn LedController>> {
    let lights = SerialLeds::open(port.clone(), SerialOptions::default())
        .await
        .with_context(|| format!("opening the LED controller on {label}"))?;
    Ok(lights)
}

#[cfg(feature = "gpio")]
pub(super) async fn open_gpio(config: &Config) -> anyhow::Result<Arc<dyn LedController>> {
    let l = crate::hw::leds::gpio::GpioLeds::open(&config.gpio)
        .await
        .context("opening the GPIO LEDs")?;
    Ok(l)
}

#[cfg(not(feature = "gpio"))]
pub(super) async fn open_gpio(_: &Config) -> anyhow::Result<Arc<dyn LedController>> {
    anyhow::bail!("lights = gpio needs rigd built with --features gpio (on the Raspberry Pi)")
}

/// The camera `spec` names (not the simulated ones, which the simulated rig opens).
pub(super) async fn open_camera(spec: &CameraSpec) -> anyhow::Result<Arc<dyn Camera>> {
    match spec {
        #[cfg(feature = "aravis")]
        CameraSpec::Aravis { device } => {
            use crate::hw::camera::aravis::{AravisCamera, AravisOptions};
            let device = device.clone();
            let c = tokio::task::spawn_blocking(move || {
                AravisCamera::open(device.as_deref(), AravisOptions::default())
            })
            .await?
            .context("opening the GenICam camera")?;
            Ok(Arc::new(c))
        }
        #[cfg(feature = "v4l2")]
        CameraSpec::V4l2 { device } => {
            use crate::hw::camera::uvc::UvcOptions;
            use crate::hw::camera::v4l2::V4l2Camera;
            let device = device.clone();
            let c = tokio::task::spawn_blocking(move || {
                V4l2Camera::open(device.as_deref(), UvcOptions::default())
            })
            .await?
            .context("opening the V4L2 camera")?;
            Ok(Arc::new(c))
        }
        #[cfg(not(feature = "aravis"))]
        CameraSpec::Aravis { .. } => {
            anyhow::bail!(
                "camera aravis needs rigd built with --features aravis (Debian: libaravis-dev)"
            )
        }
        #[cfg(not(feature = "v4l2"))]
        CameraSpec::V4l2 { .. } => {
            anyhow::bail!(
                "camera v4l2 needs rigd built with --features v4l2 (Debian: libclang-dev)"
            )
        }
        CameraSpec::Sim | CameraSpec::AravisSim => unreachable!("handled by backends()"),
    }
}
