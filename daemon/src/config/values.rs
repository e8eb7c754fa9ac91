//! The configuration's value types, each parsed the same way from TOML, environment and
//! flags (`FromStr`), with messages that say what is accepted.

use std::fmt;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::str::FromStr;

use serde::Deserialize;

/// Which camera backend to use.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum CameraSpec {
    /// The simulated camera (renders the simulated scene).
    Sim,
    /// A GenICam camera through aravis (GigE Vision, USB3 Vision); the first one found, or
    /// the one with this device id.
    Aravis {
        /// Aravis device id, e.g. `Basler-21234567`.
        device: Option<String>,
    },
    /// Aravis's simulated GigE Vision camera, serving rendered frames over the real protocol.
    AravisSim,
    /// A UVC camera through V4L2; `/dev/video0` unless given.
    V4l2 {
        /// Device node.
        device: Option<PathBuf>,
    },
}

impl FromStr for CameraSpec {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let (kind, arg) = match s.split_once(':') {
            Some((k, a)) => (k, Some(a)),
            None => (s, None),
        };
        let arg = arg.filter(|a| !a.is_empty());
        Ok(match (kind, arg) {
            ("sim", None) => CameraSpec::Sim,
            ("aravis-sim", None) => CameraSpec::AravisSim,
            ("aravis", d) => CameraSpec::Aravis {
                device: d.map(str::to_owned),
            },
            ("v4l2", d) => CameraSpec::V4l2 {
                device: d.map(PathBuf::from),
            },
            ("sim" | "aravis-sim", Some(_)) => {
                return Err(format!("camera {s:?}: {kind} takes no argument"));
            }
            _ => {
                return Err(format!(
                    "unknown camera {s:?} (expected sim, aravis[:DEVICE-ID], aravis-sim or v4l2[:/dev/videoN])"
                ));
            }
        })
    }
}

impl fmt::Display for CameraSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            CameraSpec::Sim => f.write_str("sim"),
            CameraSpec::AravisSim => f.write_str("aravis-sim"),
            CameraSpec::Aravis { device: None } => f.write_str("aravis"),
            CameraSpec::Aravis { device: Some(d) } => write!(f, "aravis:{d}"),
            CameraSpec::V4l2 { device: None } => f.write_str("v4l2"),
            CameraSpec::V4l2 { device: Some(d) } => write!(f, "v4l2:{}", d.display()),
        }
    }
}

/// Which LED backend to use.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum LedsSpec {
    /// The simulated LED controller (the firmware's logic behind a pseudo-terminal).
    Sim,
    /// The LED controller on this serial port (USB CDC, VID:PID 1209:0001).
    Serial(PathBuf),
    /// LEDs on the Raspberry Pi's GPIO pins, timed by the host.
    Gpio,
}

impl FromStr for LedsSpec {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.split_once(':') {
            None if s == "sim" => Ok(LedsSpec::Sim),
            None if s == "gpio" => Ok(LedsSpec::Gpio),
            None if s == "serial" => {
                Err("lights \"serial\" needs a port: serial:/dev/ttyACM0 (or the udev link)".into())
            }
            Some(("serial", p)) if !p.is_empty() => Ok(LedsSpec::Serial(PathBuf::from(p))),
            Some(("serial", _)) => Err("lights \"serial:\" needs a port after the colon".into()),
            _ => Err(format!(
                "unknown lights {s:?} (expected sim, serial:PATH or gpio)"
            )),
        }
    }
}

impl fmt::Display for LedsSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            LedsSpec::Sim => f.write_str("sim"),
            LedsSpec::Serial(p) => write!(f, "serial:{}", p.display()),
            LedsSpec::Gpio => f.write_str("gpio"),
        }
    }
}

/// Where a capture's object mask comes from.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum MaskSpec {
    /// From the stack itself: the lit frames against the dark frame (`calib::auto_mask`).
    Auto,
    /// The simulated scene's exact mask (simulated cameras only).
    Scene,
    /// A fixed mask image (PNG, white on the object), the size of the frames.
    File(PathBuf),
}

impl FromStr for MaskSpec {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "auto" => Ok(MaskSpec::Auto),
            "scene" => Ok(MaskSpec::Scene),
            "" => Err("mask: expected auto, scene or the path of a PNG".into()),
            p => Ok(MaskSpec::File(PathBuf::from(p))),
        }
    }
}

impl fmt::Display for MaskSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            MaskSpec::Auto => f.write_str("auto"),
            MaskSpec::Scene => f.write_str("scene"),
            MaskSpec::File(p) => write!(f, "{}", p.display()),
        }
    }
}

/// The robot server's address, or `off`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RobotListen(pub Option<SocketAddr>);

impl FromStr for RobotListen {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        if s == "off" {
            return Ok(RobotListen(None));
        }
        s.parse()
            .map(|a| RobotListen(Some(a)))
            .map_err(|_| format!("{s:?} is not ADDRESS:PORT (e.g. 127.0.0.1:9100) or off"))
    }
}

/// A size in bytes: `1048576`, `1 MiB`, `512KiB`, `2GB` (KiB/MiB/GiB are powers of 1024,
/// kB/MB/GB of 1000).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub struct ByteSize(pub u64);

impl FromStr for ByteSize {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let t = s.trim();
        let split = t.find(|c: char| !c.is_ascii_digit()).unwrap_or(t.len());
        let (num, unit) = t.split_at(split);
        let n: u64 = num
            .parse()
            .map_err(|_| format!("{s:?} is not a size (e.g. 1048576, 16 MiB, 1GB)"))?;
        let mult: u64 = match unit.trim() {
            "" | "B" => 1,
            "KiB" => 1 << 10,
            "MiB" => 1 << 20,
            "GiB" => 1 << 30,
            "kB" | "KB" => 1_000,
            "MB" => 1_000_000,
            "GB" => 1_000_000_000,
            u => {
                return Err(format!(
                    "{s:?}: unknown unit {u:?} (B, KiB, MiB, GiB, kB, MB, GB)"
                ));
            }
        };
        n.checked_mul(mult)
            .map(ByteSize)
            .ok_or_else(|| format!("{s:?} is too large"))
    }
}

impl fmt::Display for ByteSize {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let n = self.0;
        for (unit, size) in [("GiB", 1u64 << 30), ("MiB", 1 << 20), ("KiB", 1 << 10)] {
            if n >= size && n.is_multiple_of(size) {
                return write!(f, "{} {unit}", n / size);
            }
        }
        write!(f, "{n}")
    }
}

/// Deserialises any `FromStr` type from a TOML string.
pub(super) fn from_str<'de, D, T>(d: D) -> Result<Option<T>, D::Error>
where
    D: serde::Deserializer<'de>,
    T: FromStr<Err = String>,
{
    let s = String::deserialize(d)?;
    s.parse().map(Some).map_err(serde::de::Error::custom)
}

/// Deserialises any `FromStr` type (whatever its error) from a TOML string.
pub(super) fn from_str_any<'de, D, T>(d: D) -> Result<Option<T>, D::Error>
where
    D: serde::Deserializer<'de>,
    T: FromStr,
    T::Err: fmt::Display,
{
    let s = String::deserialize(d)?;
    s.parse().map(Some).map_err(serde::de::Error::custom)
}

/// A size from a TOML integer or string.
pub(super) fn byte_size<'de, D: serde::Deserializer<'de>>(
    d: D,
) -> Result<Option<ByteSize>, D::Error> {
    #[derive(Deserialize)]
    #[serde(untagged)]
    enum Raw {
        N(u64),
        S(String),
    }
    match Raw::deserialize(d)? {
        Raw::N(n) => Ok(Some(ByteSize(n))),
        Raw::S(s) => s.parse().map(Some).map_err(serde::de::Error::custom),
    }
}

/// The robot line server as the configuration file's `[robot]` table sets it; every key
/// optional (the defaults of [`crate::robot::RobotOptions`]).
#[derive(Clone, Debug, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotConfig {
    /// Addresses (`10.0.0.5`) and networks (`10.0.0.0/24`, `fd00::/8`) robots may connect
    /// from; empty or absent: any.
    #[serde(default)]
    pub allow: Vec<AllowedNet>,
    /// Robots connected at once.
    pub max_connections: Option<usize>,
    /// A connection idle this long (no line, no capture in flight) is closed.
    #[serde(default, deserialize_with = "crate::durations::duration")]
    pub idle_timeout: Option<std::time::Duration>,
}

impl RobotConfig {
    /// Checks ranges.
    pub fn check(&self) -> Result<(), String> {
        if let Some(n) = self.max_connections
            && !(1..=1024).contains(&n)
        {
            return Err(format!("max_connections {n} is outside 1..=1024"));
        }
        if let Some(d) = self.idle_timeout
            && d < std::time::Duration::from_secs(1)
        {
            return Err(format!(
                "idle_timeout {} is under 1s",
                humantime::format_duration(d)
            ));
        }
        Ok(())
    }

    /// The server's options: these keys over the defaults.
    pub fn options(&self) -> crate::robot::RobotOptions {
        let mut o = crate::robot::RobotOptions {
            allow: self.allow.iter().map(|a| a.0).collect(),
            ..Default::default()
        };
        if let Some(n) = self.max_connections {
            o.max_connections = n;
        }
        if let Some(d) = self.idle_timeout {
            o.idle_timeout = d;
        }
        o
    }
}

/// One entry of `[robot] allow`: an address (a network of one) or a CIDR network.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct AllowedNet(pub ipnet::IpNet);

impl FromStr for AllowedNet {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let s = s.trim();
        if let Ok(n) = s.parse::<ipnet::IpNet>() {
            return Ok(AllowedNet(n.trunc()));
        }
        s.parse::<std::net::IpAddr>()
            .map(|a| AllowedNet(ipnet::IpNet::from(a)))
            .map_err(|_| {
                format!("{s:?} is neither an address (10.0.0.5) nor a network (10.0.0.0/24)")
            })
    }
}

impl<'de> Deserialize<'de> for AllowedNet {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        String::deserialize(d)?
            .parse()
            .map_err(serde::de::Error::custom)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn robot_allow_entries_are_addresses_or_networks() {
        let n = |s: &str| s.parse::<AllowedNet>().map(|a| a.0.to_string());
        assert_eq!(n("10.0.0.5").unwrap(), "10.0.0.5/32");
        assert_eq!(n(" 10.0.0.77/24 ").unwrap(), "10.0.0.0/24");
        assert_eq!(n("fd00::1").unwrap(), "fd00::1/128");
        let e = n("10.0.0.0/33").unwrap_err();
        assert!(e.contains("neither an address"), "{e}");
        assert!(n("robot-1").is_err());
    }

    #[test]
    fn specs_round_trip_and_explain_themselves() {
        for s in [
            "sim",
            "aravis",
            "aravis:Basler-123",
            "aravis-sim",
            "v4l2",
            "v4l2:/dev/video2",
        ] {
            assert_eq!(s.parse::<CameraSpec>().unwrap().to_string(), s);
        }
        let e = "usb".parse::<CameraSpec>().unwrap_err();
        assert!(e.contains("expected sim, aravis"), "{e}");
        assert!("sim:x".parse::<CameraSpec>().is_err());
        for s in ["sim", "gpio", "serial:/dev/ttyACM0"] {
            assert_eq!(s.parse::<LedsSpec>().unwrap().to_string(), s);
        }
        assert!(
            "serial"
                .parse::<LedsSpec>()
                .unwrap_err()
                .contains("needs a port")
        );
        assert!(
            "leds"
                .parse::<LedsSpec>()
                .unwrap_err()
                .contains("sim, serial:PATH or gpio")
        );
        assert_eq!("off".parse::<RobotListen>().unwrap(), RobotListen(None));
        assert!(
            "9100"
                .parse::<RobotListen>()
                .unwrap_err()
                .contains("ADDRESS:PORT")
        );
    }

    #[test]
    fn sizes() {
        assert_eq!("1048576".parse::<ByteSize>().unwrap(), ByteSize(1 << 20));
        assert_eq!("16 MiB".parse::<ByteSize>().unwrap(), ByteSize(16 << 20));
        assert_eq!("2GB".parse::<ByteSize>().unwrap(), ByteSize(2_000_000_000));
        assert_eq!(ByteSize(256 << 20).to_string(), "256 MiB");
        assert!(
            "12 parsecs"
                .parse::<ByteSize>()
                .unwrap_err()
                .contains("unknown unit")
        );
        assert!("-1".parse::<ByteSize>().is_err());
        assert!(
            "99999999999 GiB"
                .parse::<ByteSize>()
                .unwrap_err()
                .contains("too large")
        );
    }
}
