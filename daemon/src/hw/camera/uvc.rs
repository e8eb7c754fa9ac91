//! What the V4L2 backend decides without a device, so that it is tested on any machine:
//! which format to take, which control values to write, which frames are stale.
//!
//! # Format
//! [`choose_format`] prefers uncompressed formats, the deepest first: for colour YUYV,
//! then Y16, GREY, MJPEG; for mono Y16, GREY, YUYV, MJPEG; at the size asked for, else the
//! largest offered. [`default_transfer`]: UVC cameras encode YUYV, GREY and MJPEG with an
//! sRGB-like curve, which is undone; Y16 is taken as linear (raw sensors).
//!
//! # Controls
//! [`plan_controls`] turns off auto exposure, exposure priority, auto gain, auto white
//! balance and backlight compensation first, then writes the absolute exposure (V4L2 units
//! of 100 us), the gain and a fixed white balance. A camera without manual exposure is
//! refused: photometric stereo needs a fixed, known exposure.
//!
//! # Stale frames and the limits of software-timed capture
//! A UVC camera streams without triggers. After an LED changes, the buffers already queued
//! and the frame being exposed show the old lighting. [`StaleFilter`] accepts a frame only
//! when its exposure began after the change (from the buffer timestamp: start of exposure
//! where the driver says so, else end of frame minus a frame interval and the exposure)
//! and at least `min_discard` frames have been dropped since. So each LED costs between
//! one and `min_discard + 2` frame intervals plus the exposure (at 30 frames/s, 70 to 130 ms;
//! a 16-LED capture about 2 s), the LED stays lit that long (count it in the thermal limit),
//! the exposure can be timed no better than the host's scheduling, and a rolling shutter
//! mixes two lightings in one frame unless the LED changes only between frames.

use std::time::Duration;

use super::convert::{ColorMode, Transfer};
use super::{CameraError, CameraSettings};

/// A format a UVC camera sends.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum UvcFormat {
    /// 16-bit luma.
    Y16,
    /// 8-bit luma.
    Grey,
    /// YUV 4:2:2.
    Yuyv,
    /// Motion JPEG (lossy).
    Mjpeg,
}

impl UvcFormat {
    /// The V4L2 fourcc.
    pub fn fourcc(self) -> [u8; 4] {
        match self {
            UvcFormat::Y16 => *b"Y16 ",
            UvcFormat::Grey => *b"GREY",
            UvcFormat::Yuyv => *b"YUYV",
            UvcFormat::Mjpeg => *b"MJPG",
        }
    }

    /// The format with this fourcc, if it is one we read.
    pub fn from_fourcc(f: [u8; 4]) -> Option<UvcFormat> {
        [
            UvcFormat::Y16,
            UvcFormat::Grey,
            UvcFormat::Yuyv,
            UvcFormat::Mjpeg,
        ]
        .into_iter()
        .find(|u| u.fourcc() == f)
    }
}

/// One format and frame size a device offers.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Offer {
    /// Format.
    pub format: UvcFormat,
    /// Width.
    pub width: u32,
    /// Height.
    pub height: u32,
}

/// The offer to take (see the module doc).
pub fn choose_format(
    offers: &[Offer],
    color: ColorMode,
    size: Option<(u32, u32)>,
) -> Result<Offer, CameraError> {
    let order: &[UvcFormat] = match color {
        ColorMode::Rgb => &[
            UvcFormat::Yuyv,
            UvcFormat::Y16,
            UvcFormat::Grey,
            UvcFormat::Mjpeg,
        ],
        ColorMode::Mono => &[
            UvcFormat::Y16,
            UvcFormat::Grey,
            UvcFormat::Yuyv,
            UvcFormat::Mjpeg,
        ],
    };
    for &f in order {
        let mut of_f: Vec<&Offer> = offers.iter().filter(|o| o.format == f).collect();
        if of_f.is_empty() {
            continue;
        }
        if let Some((w, h)) = size {
            if let Some(o) = of_f.iter().find(|o| (o.width, o.height) == (w, h)) {
                return Ok(**o);
            }
            continue;
        }
        of_f.sort_by_key(|o| (o.width as u64) * (o.height as u64));
        return Ok(**of_f.last().expect("not empty"));
    }
    let listed: Vec<String> = offers
        .iter()
        .map(|o| {
            format!(
                "{} {}x{}",
                String::from_utf8_lossy(&o.format.fourcc()).trim(),
                o.width,
                o.height
            )
        })
        .collect();
    Err(CameraError::Config(match size {
        Some((w, h)) => format!(
            "the camera offers no YUYV, GREY, Y16 or MJPEG at {w}x{h} (it offers {})",
            listed.join(", ")
        ),
        None => "the camera offers none of YUYV, GREY, Y16, MJPEG".into(),
    }))
}

/// The curve a UVC camera applies to `format`, to be undone.
pub fn default_transfer(format: UvcFormat) -> Transfer {
    match format {
        UvcFormat::Y16 => Transfer::Linear,
        _ => Transfer::Srgb,
    }
}

/// V4L2 control ids (`linux/v4l2-controls.h`).
pub mod cid {
    /// Auto exposure mode (menu; 1 = manual).
    pub const EXPOSURE_AUTO: u32 = 0x009a_0901;
    /// Exposure in units of 100 us.
    pub const EXPOSURE_ABSOLUTE: u32 = 0x009a_0902;
    /// Whether auto exposure may lower the frame rate.
    pub const EXPOSURE_AUTO_PRIORITY: u32 = 0x009a_0903;
    /// Auto white balance.
    pub const AUTO_WHITE_BALANCE: u32 = 0x0098_090c;
    /// Auto gain.
    pub const AUTOGAIN: u32 = 0x0098_0912;
    /// Gain (device units).
    pub const GAIN: u32 = 0x0098_0913;
    /// White balance temperature, kelvin.
    pub const WHITE_BALANCE_TEMPERATURE: u32 = 0x0098_091a;
    /// Backlight compensation.
    pub const BACKLIGHT_COMPENSATION: u32 = 0x0098_091c;
}

/// `V4L2_EXPOSURE_MANUAL`.
const EXPOSURE_MANUAL: i64 = 1;

/// What a device says about one control.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ControlInfo {
    /// Control id.
    pub id: u32,
    /// Smallest value.
    pub min: i64,
    /// Largest value.
    pub max: i64,
    /// Step between values (0 or 1: any).
    pub step: u64,
    /// The device's default.
    pub default: i64,
}

/// How the V4L2 backend runs a camera.
#[derive(Clone, Debug)]
pub struct UvcOptions {
    /// Colour or mono.
    pub color: ColorMode,
    /// Frame size; `None`: the largest of the chosen format.
    pub size: Option<(u32, u32)>,
    /// The curve to undo; `None`: [`default_transfer`].
    pub transfer: Option<Transfer>,
    /// Gain control steps per dB (UVC gain has no unit); `None` refuses any gain but 0 dB,
    /// which is the control's minimum.
    pub gain_steps_per_db: Option<f64>,
    /// Fixed white balance in kelvin; `None` keeps the device's default.
    pub white_balance_k: Option<i64>,
    /// Frames dropped after each trigger at least, whatever their timestamps say.
    pub min_discard: u32,
    /// Buffers in the stream.
    pub buffers: u32,
}

impl Default for UvcOptions {
    fn default() -> Self {
        UvcOptions {
            color: ColorMode::Rgb,
            size: None,
            transfer: None,
            gain_steps_per_db: None,
            white_balance_k: None,
            min_discard: 1,
            buffers: 4,
        }
    }
}

/// Control writes for one set of settings, in the order to make them.
#[derive(Clone, Debug, PartialEq)]
pub struct ControlPlan {
    /// `(control id, value)`.
    pub writes: Vec<(u32, i64)>,
    /// The exposure the camera will use (its units are 100 us).
    pub exposure: Duration,
}

fn snap(c: &ControlInfo, v: i64) -> i64 {
    if c.step <= 1 {
        return v;
    }
    let step = c.step as i64;
    c.min + ((v - c.min) as f64 / step as f64).round() as i64 * step
}

/// The control writes that give `settings` on a device with `controls`.
pub fn plan_controls(
    controls: &[ControlInfo],
    settings: &CameraSettings,
    options: &UvcOptions,
) -> Result<ControlPlan, CameraError> {
    let find = |id| controls.iter().find(|c| c.id == id);
    let mut writes = Vec::new();
    // Automatic features off first: the manual controls are inactive while they run.
    match find(cid::EXPOSURE_AUTO) {
        Some(c) if (c.min..=c.max).contains(&EXPOSURE_MANUAL) => {
            writes.push((c.id, EXPOSURE_MANUAL))
        }
        Some(_) => {
            return Err(CameraError::Config(
                "the camera cannot turn auto exposure off".into(),
            ));
        }
        None => {}
    }
    for id in [
        cid::EXPOSURE_AUTO_PRIORITY,
        cid::AUTOGAIN,
        cid::AUTO_WHITE_BALANCE,
    ] {
        if let Some(c) = find(id) {
            writes.push((id, c.min.max(0)));
        }
    }
    if let Some(c) = find(cid::BACKLIGHT_COMPENSATION) {
        writes.push((c.id, c.min));
    }
    let Some(e) = find(cid::EXPOSURE_ABSOLUTE) else {
        return Err(CameraError::Config(
            "the camera has no manual exposure (exposure_absolute)".into(),
        ));
    };
    let want = snap(e, (settings.exposure_us as f64 / 100.0).round() as i64);
    if want < e.min || want > e.max {
        return Err(CameraError::Config(format!(
            "exposure {} us is outside the camera's {}..={} us",
            settings.exposure_us,
            e.min * 100,
            e.max * 100
        )));
    }
    writes.push((e.id, want));
    match (find(cid::GAIN), settings.gain_db, options.gain_steps_per_db) {
        (Some(g), 0.0, _) => writes.push((g.id, g.min)),
        (Some(g), db, Some(per_db)) => {
            let v = snap(g, g.min + (db as f64 * per_db).round() as i64);
            if v < g.min || v > g.max {
                return Err(CameraError::Config(format!(
                    "gain {db} dB ({v} steps) is outside the camera's {}..={}",
                    g.min, g.max
                )));
            }
            writes.push((g.id, v));
        }
        (Some(_), db, None) => {
            return Err(CameraError::Config(format!(
                "UVC gain has no unit: set gain_steps_per_db to use {db} dB"
            )));
        }
        (None, db, _) if db != 0.0 => {
            return Err(CameraError::Config("the camera has no gain control".into()));
        }
        (None, _, _) => {}
    }
    if let Some(c) = find(cid::WHITE_BALANCE_TEMPERATURE) {
        let k = options
            .white_balance_k
            .unwrap_or(c.default)
            .clamp(c.min, c.max);
        writes.push((c.id, snap(c, k)));
    }
    Ok(ControlPlan {
        writes,
        exposure: Duration::from_micros(want as u64 * 100),
    })
}

/// When a buffer's timestamp was taken.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StampSource {
    /// At the start of exposure (`V4L2_BUF_FLAG_TSTAMP_SRC_SOE`).
    StartOfExposure,
    /// When the last byte arrived (`V4L2_BUF_FLAG_TSTAMP_SRC_EOF`, the default).
    EndOfFrame,
}

/// Drops frames exposed before the last trigger (an LED change); see the module doc.
#[derive(Clone, Debug)]
pub struct StaleFilter {
    min_discard: u32,
    armed_at_us: Option<u64>,
    discarded: u32,
}

impl StaleFilter {
    /// A filter that drops at least `min_discard` frames after each trigger.
    pub fn new(min_discard: u32) -> StaleFilter {
        StaleFilter {
            min_discard,
            armed_at_us: None,
            discarded: 0,
        }
    }

    /// The lighting changed at `now_us` (the buffers' clock, CLOCK_MONOTONIC).
    pub fn arm(&mut self, now_us: u64) {
        self.armed_at_us = Some(now_us);
        self.discarded = 0;
    }

    /// Whether a trigger waits for its frame.
    pub fn armed(&self) -> bool {
        self.armed_at_us.is_some()
    }

    /// Whether to deliver a frame stamped `stamp_us`; a delivered frame disarms the filter.
    pub fn accept(
        &mut self,
        stamp_us: u64,
        source: StampSource,
        exposure: Duration,
        interval: Duration,
    ) -> bool {
        let Some(armed) = self.armed_at_us else {
            return false;
        };
        let exposure_us = exposure.as_micros() as u64;
        let began = match source {
            StampSource::StartOfExposure => stamp_us,
            StampSource::EndOfFrame => {
                stamp_us.saturating_sub(interval.as_micros() as u64 + exposure_us)
            }
        };
        if began >= armed && self.discarded >= self.min_discard {
            self.armed_at_us = None;
            true
        } else {
            self.discarded += 1;
            false
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn offer(format: UvcFormat, width: u32, height: u32) -> Offer {
        Offer {
            format,
            width,
            height,
        }
    }

    #[test]
    fn formats_are_chosen_uncompressed_and_deepest_first() {
        let offers = [
            offer(UvcFormat::Mjpeg, 1920, 1080),
            offer(UvcFormat::Yuyv, 640, 480),
            offer(UvcFormat::Yuyv, 1280, 720),
            offer(UvcFormat::Grey, 1280, 720),
        ];
        assert_eq!(
            choose_format(&offers, ColorMode::Rgb, None).unwrap(),
            offer(UvcFormat::Yuyv, 1280, 720)
        );
        assert_eq!(
            choose_format(&offers, ColorMode::Mono, None).unwrap(),
            offer(UvcFormat::Grey, 1280, 720)
        );
        // A size only MJPEG has.
        assert_eq!(
            choose_format(&offers, ColorMode::Rgb, Some((1920, 1080))).unwrap(),
            offer(UvcFormat::Mjpeg, 1920, 1080)
        );
        let e = choose_format(&offers, ColorMode::Rgb, Some((800, 600))).unwrap_err();
        assert!(e.to_string().contains("YUYV 640x480"), "{e}");
        assert!(choose_format(&[], ColorMode::Rgb, None).is_err());
        assert_eq!(UvcFormat::from_fourcc(*b"Y16 "), Some(UvcFormat::Y16));
        assert_eq!(UvcFormat::from_fourcc(*b"NV12"), None);
        assert_eq!(default_transfer(UvcFormat::Yuyv), Transfer::Srgb);
        assert_eq!(default_transfer(UvcFormat::Y16), Transfer::Linear);
    }

    /// A typical UVC webcam's controls.
    fn webcam() -> Vec<ControlInfo> {
        let c = |id, min, max, step, default| ControlInfo {
            id,
            min,
            max,
            step,
            default,
        };
        vec![
            c(cid::EXPOSURE_AUTO, 0, 3, 1, 3),
            c(cid::EXPOSURE_ABSOLUTE, 3, 2047, 1, 250),
            c(cid::EXPOSURE_AUTO_PRIORITY, 0, 1, 1, 1),
            c(cid::AUTO_WHITE_BALANCE, 0, 1, 1, 1),
            c(cid::WHITE_BALANCE_TEMPERATURE, 2000, 6500, 10, 4000),
            c(cid::GAIN, 0, 255, 1, 64),
            c(cid::BACKLIGHT_COMPENSATION, 0, 1, 1, 1),
        ]
    }

    #[test]
    fn automatic_features_go_off_before_the_manual_values_are_written() {
        let s = CameraSettings {
            exposure_us: 20_000,
            ..CameraSettings::default()
        };
        let plan = plan_controls(&webcam(), &s, &UvcOptions::default()).unwrap();
        let pos = |id| plan.writes.iter().position(|w| w.0 == id).unwrap();
        assert_eq!(plan.writes[pos(cid::EXPOSURE_AUTO)].1, 1, "manual");
        assert_eq!(plan.writes[pos(cid::AUTO_WHITE_BALANCE)].1, 0);
        assert_eq!(plan.writes[pos(cid::EXPOSURE_AUTO_PRIORITY)].1, 0);
        assert_eq!(plan.writes[pos(cid::BACKLIGHT_COMPENSATION)].1, 0);
        assert!(pos(cid::EXPOSURE_AUTO) < pos(cid::EXPOSURE_ABSOLUTE));
        assert!(pos(cid::AUTO_WHITE_BALANCE) < pos(cid::WHITE_BALANCE_TEMPERATURE));
        assert_eq!(
            plan.writes[pos(cid::EXPOSURE_ABSOLUTE)].1,
            200,
            "100 us units"
        );
        assert_eq!(plan.exposure, Duration::from_millis(20));
        assert_eq!(plan.writes[pos(cid::GAIN)].1, 0, "0 dB is the least gain");
        assert_eq!(plan.writes[pos(cid::WHITE_BALANCE_TEMPERATURE)].1, 4000);
    }

    #[test]
    fn values_snap_to_steps_and_out_of_range_settings_are_refused() {
        let mut cams = webcam();
        cams[1].step = 4;
        cams[1].min = 4;
        let s = CameraSettings {
            exposure_us: 1_050,
            gain_db: 3.0,
            ..CameraSettings::default()
        };
        let opts = UvcOptions {
            gain_steps_per_db: Some(10.0),
            white_balance_k: Some(5003),
            ..UvcOptions::default()
        };
        let plan = plan_controls(&cams, &s, &opts).unwrap();
        let get = |id| plan.writes.iter().find(|w| w.0 == id).unwrap().1;
        // 10.5 units -> 11 -> snapped to 4 + 4k: 12.
        assert_eq!(get(cid::EXPOSURE_ABSOLUTE), 12);
        assert_eq!(plan.exposure, Duration::from_micros(1_200));
        assert_eq!(get(cid::GAIN), 30);
        assert_eq!(get(cid::WHITE_BALANCE_TEMPERATURE), 5000);
        let long = CameraSettings {
            exposure_us: 300_000,
            ..CameraSettings::default()
        };
        let e = plan_controls(&webcam(), &long, &UvcOptions::default()).unwrap_err();
        assert!(e.to_string().contains("300..=204700 us"), "{e}");
        let e = plan_controls(&webcam(), &s, &UvcOptions::default()).unwrap_err();
        assert!(e.to_string().contains("gain_steps_per_db"), "{e}");
        let no_manual: Vec<ControlInfo> = webcam()
            .into_iter()
            .filter(|c| c.id != cid::EXPOSURE_ABSOLUTE)
            .collect();
        let e = plan_controls(
            &no_manual,
            &CameraSettings::default(),
            &UvcOptions::default(),
        )
        .unwrap_err();
        assert!(e.to_string().contains("no manual exposure"), "{e}");
        let mut auto_only = webcam();
        auto_only[0].min = 2;
        assert!(
            plan_controls(
                &auto_only,
                &CameraSettings::default(),
                &UvcOptions::default()
            )
            .is_err()
        );
    }

    #[test]
    fn frames_exposed_before_the_led_change_are_dropped() {
        let ms = Duration::from_millis(1);
        let (exposure, interval) = (10 * ms, 33 * ms);
        let mut f = StaleFilter::new(1);
        // Nothing is delivered until a trigger.
        assert!(!f.accept(1_000_000, StampSource::EndOfFrame, exposure, interval));
        f.arm(1_000_000);
        // End-of-frame stamps: exposure began 43 ms before the stamp.
        assert!(!f.accept(1_020_000, StampSource::EndOfFrame, exposure, interval));
        assert!(!f.accept(1_040_000, StampSource::EndOfFrame, exposure, interval));
        assert!(f.accept(1_045_000, StampSource::EndOfFrame, exposure, interval));
        assert!(!f.armed());
        assert!(!f.accept(1_078_000, StampSource::EndOfFrame, exposure, interval));
        // Start-of-exposure stamps, and the minimum count even when stamps look fine.
        let mut f = StaleFilter::new(2);
        f.arm(2_000_000);
        assert!(!f.accept(2_001_000, StampSource::StartOfExposure, exposure, interval));
        assert!(!f.accept(2_034_000, StampSource::StartOfExposure, exposure, interval));
        assert!(f.accept(2_067_000, StampSource::StartOfExposure, exposure, interval));
        // A new trigger starts the count again.
        f.arm(3_000_000);
        assert!(!f.accept(2_999_000, StampSource::StartOfExposure, exposure, interval));
        assert!(!f.accept(3_001_000, StampSource::StartOfExposure, exposure, interval));
        assert!(f.accept(3_034_000, StampSource::StartOfExposure, exposure, interval));
    }
}
