//! Serial ports: which one (a path or a USB VID:PID), opening it raw and non-blocking, async
//! reads and writes through tokio's `AsyncFd`, and listing what is attached.

use std::fmt;
use std::io;
use std::os::fd::AsRawFd;
use std::path::PathBuf;
use std::str::FromStr;
use std::time::Duration;

use nix::fcntl::{FcntlArg, OFlag, fcntl};
use serialport::{SerialPortType, TTYPort};
use tokio::io::unix::AsyncFd;

use super::LedError;

/// pid.codes' test VID:PID, which `firmware/rp2040` uses.
pub const RIG_USB_ID: (u16, u16) = (0x1209, 0x0001);

/// Which port: a device path (`/dev/ttyACM0`, `/dev/rig-leds`) or the first port with a USB
/// VID:PID (written `usb:1209:0001`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum PortSpec {
    /// A device path.
    Path(PathBuf),
    /// A USB vendor and product ID.
    Usb {
        /// Vendor ID.
        vid: u16,
        /// Product ID.
        pid: u16,
    },
}

impl Default for PortSpec {
    fn default() -> Self {
        PortSpec::Usb {
            vid: RIG_USB_ID.0,
            pid: RIG_USB_ID.1,
        }
    }
}

impl FromStr for PortSpec {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let Some(id) = s.strip_prefix("usb:") else {
            return Ok(PortSpec::Path(PathBuf::from(s)));
        };
        let (vid, pid) = id
            .split_once(':')
            .ok_or_else(|| format!("`{s}`: write a USB ID as usb:VID:PID, e.g. usb:1209:0001"))?;
        let hex = |h: &str| {
            u16::from_str_radix(h, 16).map_err(|_| format!("`{h}` is not a 4-digit hex USB ID"))
        };
        Ok(PortSpec::Usb {
            vid: hex(vid)?,
            pid: hex(pid)?,
        })
    }
}

impl fmt::Display for PortSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            PortSpec::Path(p) => write!(f, "{}", p.display()),
            PortSpec::Usb { vid, pid } => write!(f, "usb:{vid:04x}:{pid:04x}"),
        }
    }
}

/// One serial port on this machine.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PortListing {
    /// Device path.
    pub path: String,
    /// USB `(vid, pid)`, if it is a USB port.
    pub usb: Option<(u16, u16)>,
    /// Manufacturer, product and serial number strings, where known.
    pub description: String,
    /// Whether it carries the rig controller's USB ID.
    pub is_rig: bool,
}

/// The serial ports attached now.
pub fn list_ports() -> Result<Vec<PortListing>, LedError> {
    let ports = serialport::available_ports().map_err(|e| LedError::NoPort {
        path: "(listing)".into(),
        reason: e.to_string(),
    })?;
    Ok(ports
        .into_iter()
        .map(|p| {
            let (usb, description) = match &p.port_type {
                SerialPortType::UsbPort(u) => {
                    let parts = [&u.manufacturer, &u.product, &u.serial_number];
                    let text: Vec<&str> = parts.iter().filter_map(|s| s.as_deref()).collect();
                    (Some((u.vid, u.pid)), text.join(" / "))
                }
                SerialPortType::PciPort => (None, "PCI".into()),
                SerialPortType::BluetoothPort => (None, "Bluetooth".into()),
                SerialPortType::Unknown => (None, String::new()),
            };
            PortListing {
                is_rig: usb == Some(RIG_USB_ID),
                path: p.port_name,
                usb,
                description,
            }
        })
        .collect())
}

/// The device path for `spec` now.
pub fn resolve(spec: &PortSpec) -> Result<String, LedError> {
    match spec {
        PortSpec::Path(p) => Ok(p.to_string_lossy().into_owned()),
        PortSpec::Usb { vid, pid } => {
            let ports = list_ports()?;
            if let Some(p) = ports.iter().find(|p| p.usb == Some((*vid, *pid))) {
                return Ok(p.path.clone());
            }
            let seen: Vec<String> = ports.iter().map(|p| p.path.clone()).collect();
            Err(LedError::NotFound {
                vid: *vid,
                pid: *pid,
                seen: if seen.is_empty() {
                    "none".into()
                } else {
                    seen.join(", ")
                },
            })
        }
    }
}

/// An open serial port with async reads and writes.
pub struct AsyncPort {
    fd: AsyncFd<TTYPort>,
    name: String,
}

impl AsyncPort {
    /// Opens `path` raw at 115200 baud (CDC-ACM ignores it), exclusively, non-blocking.
    /// Needs a tokio runtime.
    pub fn open(path: &str) -> Result<AsyncPort, LedError> {
        let no_port = |reason: String| LedError::NoPort {
            path: path.into(),
            reason,
        };
        let port = serialport::new(path, 115_200)
            .timeout(Duration::ZERO)
            .open_native()
            .map_err(|e| no_port(e.to_string()))?;
        let fd = port.as_raw_fd();
        let flags = fcntl(fd, FcntlArg::F_GETFL).map_err(|e| no_port(e.to_string()))?;
        let flags = OFlag::from_bits_truncate(flags) | OFlag::O_NONBLOCK;
        fcntl(fd, FcntlArg::F_SETFL(flags)).map_err(|e| no_port(e.to_string()))?;
        // SAFETY: the TTYPort owns its descriptor, closes it only when dropped (with the
        // AsyncFd), and `as_raw_fd` always returns that same descriptor.
        let fd = unsafe { AsyncFd::register(port) }.map_err(|e| no_port(e.to_string()))?;
        Ok(AsyncPort {
            fd,
            name: path.into(),
        })
    }

    /// The path it was opened by.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Reads what is there (at least one byte); `Ok(0)` means the device is gone.
    /// Cancel-safe: no bytes are lost if the future is dropped.
    pub async fn read(&self, buf: &mut [u8]) -> io::Result<usize> {
        loop {
            let mut ready = self.fd.readable().await?;
            let result = ready.try_io(|port| {
                nix::unistd::read(port.get_ref().as_raw_fd(), buf).map_err(io::Error::from)
            });
            if let Ok(result) = result {
                return result;
            }
        }
    }

    /// Writes all of `bytes`.
    pub async fn write_all(&self, mut bytes: &[u8]) -> io::Result<()> {
        while !bytes.is_empty() {
            let mut ready = self.fd.writable().await?;
            let result = ready.try_io(|port| {
                nix::unistd::write(port.get_ref().as_raw_fd(), bytes).map_err(io::Error::from)
            });
            match result {
                Ok(Ok(0)) => return Err(io::ErrorKind::WriteZero.into()),
                Ok(Ok(n)) => bytes = &bytes[n..],
                Ok(Err(e)) => return Err(e),
                Err(_would_block) => {}
            }
        }
        Ok(())
    }
}

impl Drop for AsyncPort {
    fn drop(&mut self) {
        // Exclusivity (TIOCEXCL) outlives this descriptor while anything else holds the tty
        // open (the simulator does): clear it so that the port can be opened again.
        let _ = self.fd.get_mut().set_exclusive(false);
    }
}
