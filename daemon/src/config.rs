//! The daemon's configuration: built-in defaults, then a TOML file, then environment
//! variables, then flags; each later source wins. `deploy/rigd.toml` shows every key.
//!
//! | key | default | env | flag |
//! |---|---|---|---|
//! | `listen` | `127.0.0.1:8080` | `RIGD_LISTEN` | `--listen` |
//! | `data` | `$XDG_DATA_HOME/rigd` (`~/.local/share/rigd`) | `RIGD_DATA` | `--data` |
//! | `robot_listen` | `127.0.0.1:9100` (`off` disables) | `RIGD_ROBOT_LISTEN` | `--robot-listen` |
//! | `camera` | `sim` (`aravis[:ID]`, `aravis-sim`, `v4l2[:DEV]`) | `RIGD_CAMERA` | `--camera` |
//! | `lights` | `sim` (`serial:PATH`, `gpio`) | `RIGD_LIGHTS` | `--lights` |
//! | `token` | none (no authentication) | `RIGD_TOKEN` | |
//! | `token_file` | none | `RIGD_TOKEN_FILE` | `--token-file` |
//! | `allow_unauthenticated` | `false` | `RIGD_ALLOW_UNAUTHENTICATED` | `--allow-unauthenticated` |
//! | `protect_reads` | `false` (the token guards changes only) | `RIGD_PROTECT_READS` | `--protect-reads` |
//! | `queue_size` | `8` | `RIGD_QUEUE_SIZE` | `--queue-size` |
//! | `capture_timeout` | `60s` | `RIGD_CAPTURE_TIMEOUT` | `--capture-timeout` |
//! | `max_request_bytes` | `1 MiB` | `RIGD_MAX_REQUEST_BYTES` | `--max-request-bytes` |
//! | `max_upload_bytes` | `256 MiB` | `RIGD_MAX_UPLOAD_BYTES` | `--max-upload-bytes` |
//! | `min_free_bytes` | `512 MiB` (`0` disables) | `RIGD_MIN_FREE_BYTES` | `--min-free-bytes` |
//! | `workers` | `1` | `RIGD_WORKERS` | `--workers` |
//! | `model` | none (the shipped model) | `RIGD_MODEL` | `--model` |
//! | `solver` | `cnn` (`ls`, `robust`) | `RIGD_SOLVER` | `--solver` |
//! | `cnn_flips` | `false` (average the network over the eight flips of the image: 8x the time) | `RIGD_CNN_FLIPS` | `--cnn-flips` |
//! | `calibration` | none (simulated rigs: exact) | `RIGD_CALIBRATION` | `--calibration` |
//! | `mask` | `scene` on simulated cameras, else `auto` (or a PNG path) | `RIGD_MASK` | `--mask` |
//! | `scene` | `lathe` (any `rig-sim scenes` name, or a scene file) | `RIGD_SCENE` | `--scene` |
//! | `[gpio]` | the pin map of `hw::leds::gpio::GpioConfig::default()` | | |
//! | `[inspection]` | `enabled = false`; the keys of `rig_solve::inspect::Options` | | |
//! | `[retention]` | keep everything; `max_age` (e.g. `30d`), `max_captures`, `interval` (`10m`) | | |
//! | `[remote]` | none (the network runs in-process); `url`, `model` (`mtpscnn`), `version`, `timeout` (`30s`), `token`, `token_file`, `ca`, `encoding` (`binary`, `json`), `fallback` (`local`, `ls`, `robust`, `none`) | `RIGD_REMOTE_TOKEN` (the token) | |
//! | `[robot]` | any address, 16 connections, 15 min idle; `allow` (addresses, CIDR networks), `max_connections`, `idle_timeout` | | |
//! | `[sim_camera]` | orthographic, 96 px, rig16 at 78 mm; `projection`, `distance_mm`, `focal_px`, `size` | | |
//! | `[sim_faults]` | no faults; `seed`, `serial_every`, `unplug_every`, `unplug_for` (`500ms`), `camera_every`, `camera_hang` (`3s`) | | |
//!
//! `calibration` is a folder holding `light_directions.txt` and `light_intensities.txt`
//! (what `rigd calibrate lights` and `rigd calibrate intensities` write), or one light file
//! (`.txt` in DiLiGenT's format or Relight's `.lp`; intensities are then taken as equal), with
//! one light per LED in LED order. Real LEDs need one; the simulated rig uses its exact lights
//! unless one is given.
//!
//! The file is `--config FILE` or `RIGD_CONFIG`; without either, no file is read. Unknown
//! keys are errors, so a typo never silently falls back to a default. The token has no flag
//! (command lines are visible to every user); `token_file` suits systemd credentials.
//!
//! # Layout
//! - this file: [`Config`], [`ServeArgs`], loading and precedence.
//! - `layer`: one source's values (`Layer`, whose fields are the keys every other list is
//!   derived from or checked against), checked and laid over the defaults.
//! - [`values`]: [`CameraSpec`], [`LedsSpec`], [`MaskSpec`], [`ByteSize`], [`RobotListen`],
//!   [`RobotConfig`].

mod layer;
pub mod values;

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::time::Duration;

use layer::{Layer, TokenSource, check_token, env_name, flag_name};
pub use values::{ByteSize, CameraSpec, LedsSpec, MaskSpec, RobotConfig, RobotListen};

use crate::capture::InspectionConfig;
use crate::capture::retention::RetentionPolicy;
use crate::hw::camera::sim::SimCameraSettings;
use crate::hw::leds::gpio::GpioConfig;
use crate::infer::RemoteConfig;
use rig_solve::SolverKind;

/// The simulated rig's scene unless configured.
pub const DEFAULT_SCENE: &str = "lathe";

/// The resolved configuration.
#[derive(Clone, Debug, PartialEq)]
pub struct Config {
    /// HTTP address.
    pub listen: SocketAddr,
    /// Data directory (captures and catalogue).
    pub data: PathBuf,
    /// Robot line server address; none disables it.
    pub robot_listen: Option<SocketAddr>,
    /// Camera backend.
    pub camera: CameraSpec,
    /// LED backend.
    pub lights: LedsSpec,
    /// Bearer token for mutating endpoints; none means no authentication.
    pub token: Option<String>,
    /// Serve a non-loopback `listen` without a token (else that is an error).
    pub allow_unauthenticated: bool,
    /// Reads need the token too (all but the health probes and the viewer's own files).
    pub protect_reads: bool,
    /// Captures that may wait for the rig; also the uploads in flight at once.
    pub queue_size: usize,
    /// Longest one capture may take the rig.
    pub capture_timeout: Duration,
    /// Largest HTTP request body other than uploads.
    pub max_request_bytes: u64,
    /// Largest upload (`POST /v1/reconstructions`).
    pub max_upload_bytes: u64,
    /// Free space the data directory keeps: captures are refused below it (0: no check).
    pub min_free_bytes: u64,
    /// Reconstructions run at once.
    pub workers: usize,
    /// ONNX model (its card beside it); none means the shipped model.
    pub model: Option<PathBuf>,
    /// The solver captures use when the request names none.
    pub solver: SolverKind,
    /// The network's normals averaged over the eight flips and transpositions of the image.
    pub cnn_flips: bool,
    /// Light calibration (folder or light file); none: exact (simulated rigs only).
    pub calibration: Option<PathBuf>,
    /// Where masks come from; none: `scene` for simulated cameras, else `auto`.
    pub mask: Option<MaskSpec>,
    /// The Raspberry Pi pin map, for `lights = gpio`.
    pub gpio: GpioConfig,
    /// What the simulated rig looks at: a built-in scene or a scene file.
    pub scene: String,
    /// Whether captures are inspected unless their request says, and how.
    pub inspection: InspectionConfig,
    /// The simulated camera (`camera = sim`): projection, distance, focal length, size.
    pub sim_camera: SimCameraSettings,
    /// Faults the simulated rig injects by itself (soak tests).
    pub sim_faults: crate::hw::sim_faults::SimFaults,
    /// The robot line server: who may connect, how many, how long idle.
    pub robot: RobotConfig,
    /// Which finished captures are deleted, by age or count.
    pub retention: RetentionPolicy,
    /// The inference server the CNN runs on; none: in-process.
    pub remote: Option<RemoteConfig>,
}

/// What went wrong loading the configuration; every message names its source.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ConfigError {
    /// A file could not be read.
    #[error("{path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// The TOML file is malformed, has an unknown key or a bad value.
    #[error("{path}: {message}")]
    File {
        /// The file.
        path: PathBuf,
        /// The parser's message (with line and column).
        message: String,
    },
    /// A value is out of range or malformed.
    #[error("{origin}: {message}")]
    Invalid {
        /// Where it came from: `FILE: key`, an environment variable or a flag.
        origin: String,
        /// What is wrong.
        message: String,
    },
}

/// Flags of `rigd serve`. Every flag also has an environment variable; flags win.
#[derive(Clone, Debug, Default, clap::Args)]
pub struct ServeArgs {
    /// Configuration file (TOML; see deploy/rigd.toml) [env: RIGD_CONFIG]
    #[arg(long, short = 'c', value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// HTTP address [env: RIGD_LISTEN] [default: 127.0.0.1:8080]
    #[arg(long, value_name = "ADDR:PORT")]
    pub listen: Option<SocketAddr>,
    /// Data directory [env: RIGD_DATA] [default: $XDG_DATA_HOME/rigd]
    #[arg(long, value_name = "DIR")]
    pub data: Option<PathBuf>,
    /// Robot line server address, or off [env: RIGD_ROBOT_LISTEN] [default: 127.0.0.1:9100]
    #[arg(long, value_name = "ADDR:PORT|off")]
    pub robot_listen: Option<RobotListen>,
    /// Camera: sim, aravis, aravis:ID, aravis-sim, v4l2, v4l2:DEV [env: RIGD_CAMERA] [default: sim]
    #[arg(long, value_name = "CAMERA")]
    pub camera: Option<CameraSpec>,
    /// LEDs: sim, serial:PATH, gpio [env: RIGD_LIGHTS] [default: sim]
    #[arg(long, value_name = "LIGHTS")]
    pub lights: Option<LedsSpec>,
    /// File holding the bearer token [env: RIGD_TOKEN_FILE; or the token itself in RIGD_TOKEN]
    #[arg(long, value_name = "FILE")]
    pub token_file: Option<PathBuf>,
    /// Serve a non-loopback address without a token: anyone who reaches it may start and
    /// delete captures [env: RIGD_ALLOW_UNAUTHENTICATED]
    #[arg(long)]
    pub allow_unauthenticated: bool,
    /// Reads need the token too: captures, files, events, metrics; not /healthz, /readyz
    /// or the viewer's own files [env: RIGD_PROTECT_READS]
    #[arg(long)]
    pub protect_reads: bool,
    /// Captures that may wait for the rig, and uploads in flight [env: RIGD_QUEUE_SIZE]
    /// [default: 8]
    #[arg(long, value_name = "N")]
    pub queue_size: Option<usize>,
    /// Longest one capture may take, e.g. 60s [env: RIGD_CAPTURE_TIMEOUT] [default: 60s]
    #[arg(long, value_name = "DURATION", value_parser = crate::durations::parse_duration)]
    pub capture_timeout: Option<Duration>,
    /// Largest request body, e.g. 1MiB [env: RIGD_MAX_REQUEST_BYTES] [default: 1 MiB]
    #[arg(long, value_name = "SIZE")]
    pub max_request_bytes: Option<ByteSize>,
    /// Largest upload [env: RIGD_MAX_UPLOAD_BYTES] [default: 256 MiB]
    #[arg(long, value_name = "SIZE")]
    pub max_upload_bytes: Option<ByteSize>,
    /// Free space to keep on the data directory; captures are refused below it, 0: no
    /// check [env: RIGD_MIN_FREE_BYTES] [default: 512 MiB]
    #[arg(long, value_name = "SIZE")]
    pub min_free_bytes: Option<ByteSize>,
    /// Reconstructions run at once [env: RIGD_WORKERS] [default: 1]
    #[arg(long, value_name = "N")]
    pub workers: Option<usize>,
    /// ONNX model file [env: RIGD_MODEL] [default: the shipped model]
    #[arg(long, value_name = "FILE")]
    pub model: Option<PathBuf>,
    /// Default solver: cnn, ls, robust [env: RIGD_SOLVER] [default: cnn]
    #[arg(long, value_name = "SOLVER")]
    pub solver: Option<SolverKind>,
    /// Average the network over the eight flips and transpositions of the image: more
    /// accurate, eight times the time [env: RIGD_CNN_FLIPS]
    #[arg(long)]
    pub cnn_flips: bool,
    /// Light calibration: a folder with light_directions.txt and light_intensities.txt, or a
    /// .txt/.lp light file [env: RIGD_CALIBRATION] [default: exact on the simulated rig]
    #[arg(long, value_name = "PATH")]
    pub calibration: Option<PathBuf>,
    /// Object masks: auto, scene (simulated cameras) or a PNG [env: RIGD_MASK]
    #[arg(long, value_name = "auto|scene|PNG")]
    pub mask: Option<MaskSpec>,
    /// The simulated rig's scene (see `rig-sim scenes`) or a scene file [env: RIGD_SCENE]
    /// [default: lathe]
    #[arg(long, value_name = "NAME|FILE")]
    pub scene: Option<String>,
}

/// The default data directory: `$XDG_DATA_HOME/rigd`, else `$HOME/.local/share/rigd`, else
/// `./rigd-data`.
pub fn default_data_dir(env: &dyn Fn(&str) -> Option<String>) -> PathBuf {
    if let Some(x) = env("XDG_DATA_HOME").filter(|x| Path::new(x).is_absolute()) {
        return PathBuf::from(x).join("rigd");
    }
    match env("HOME").filter(|h| !h.is_empty()) {
        Some(h) => PathBuf::from(h).join(".local/share/rigd"),
        None => PathBuf::from("rigd-data"),
    }
}

impl Config {
    /// The built-in defaults (`data` from `env`, see [`default_data_dir`]).
    pub fn defaults(env: &dyn Fn(&str) -> Option<String>) -> Config {
        Config {
            listen: SocketAddr::from(([127, 0, 0, 1], 8080)),
            data: default_data_dir(env),
            robot_listen: Some(SocketAddr::from(([127, 0, 0, 1], 9100))),
            camera: CameraSpec::Sim,
            lights: LedsSpec::Sim,
            token: None,
            allow_unauthenticated: false,
            protect_reads: false,
            queue_size: 8,
            capture_timeout: Duration::from_secs(60),
            max_request_bytes: 1 << 20,
            max_upload_bytes: 256 << 20,
            min_free_bytes: 512 << 20,
            workers: 1,
            model: None,
            solver: SolverKind::Cnn,
            cnn_flips: false,
            calibration: None,
            mask: None,
            gpio: GpioConfig::default(),
            scene: DEFAULT_SCENE.to_owned(),
            inspection: InspectionConfig::default(),
            sim_camera: SimCameraSettings::default(),
            sim_faults: Default::default(),
            robot: RobotConfig::default(),
            retention: RetentionPolicy::default(),
            remote: None,
        }
    }

    /// Defaults, then the file (`args.config` or `RIGD_CONFIG`), then `env`, then `args`.
    pub fn resolve(
        args: &ServeArgs,
        env: &dyn Fn(&str) -> Option<String>,
    ) -> Result<Config, ConfigError> {
        let mut cfg = Config::defaults(env);
        let mut token = None;
        let file = args.config.clone().or_else(|| {
            env("RIGD_CONFIG")
                .filter(|s| !s.is_empty())
                .map(PathBuf::from)
        });
        if let Some(path) = &file {
            let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
                path: path.clone(),
                source,
            })?;
            let layer = parse_file(&text, path)?;
            layer.check(&|k| format!("{}: {k}", path.display()))?;
            layer.apply(&mut cfg, &mut token);
        }
        let layer = Layer::from_env(env)?;
        layer.check(&|k| env_name(k))?;
        layer.apply(&mut cfg, &mut token);
        let layer = Layer::from_args(args);
        layer.check(&|k| flag_name(k).unwrap_or_else(|| k.to_owned()))?;
        layer.apply(&mut cfg, &mut token);
        if let Some(r) = &mut cfg.remote
            && let Some(t) = env("RIGD_REMOTE_TOKEN").filter(|t| !t.is_empty())
        {
            r.token = Some(t);
        }
        if let Some(r) = cfg.robot_listen
            && r == cfg.listen
            && r.port() != 0
        {
            return Err(ConfigError::Invalid {
                origin: "robot_listen".into(),
                message: format!("{r} is also the HTTP address (listen)"),
            });
        }
        cfg.token = match token {
            None => None,
            Some(TokenSource::Value(t)) => Some(t),
            Some(TokenSource::File(p)) => {
                let text = std::fs::read_to_string(&p).map_err(|source| ConfigError::Read {
                    path: p.clone(),
                    source,
                })?;
                let t = text.trim().to_owned();
                check_token(&t).map_err(|message| ConfigError::Invalid {
                    origin: p.display().to_string(),
                    message,
                })?;
                Some(t)
            }
        };
        if cfg.protect_reads && cfg.token.is_none() {
            return Err(ConfigError::Invalid {
                origin: "protect_reads".into(),
                message: "protecting reads needs a token: set token_file (or RIGD_TOKEN)".into(),
            });
        }
        if cfg.token.is_none() && !cfg.listen.ip().is_loopback() && !cfg.allow_unauthenticated {
            return Err(ConfigError::Invalid {
                origin: "listen".into(),
                message: format!(
                    "{} is reachable from the network and no token is set: anyone could start \
                     and delete captures. Set token_file (or RIGD_TOKEN), listen on \
                     127.0.0.1, or set allow_unauthenticated = true",
                    cfg.listen
                ),
            });
        }
        Ok(cfg)
    }

    /// Things that are allowed but probably wrong, for the log at start.
    pub fn warnings(&self) -> Vec<String> {
        let mut w = Vec::new();
        if self.token.is_none() && !self.listen.ip().is_loopback() {
            w.push(format!(
                "HTTP on {} without a token: anyone who can reach it can start and delete captures",
                self.listen
            ));
        }
        if let Some(r) = self.robot_listen
            && !r.ip().is_loopback()
            && self.robot.allow.is_empty()
        {
            w.push(format!(
                "the robot line server on {r} takes connections from any address: bind it to \
                 the robot's network or list the robots in [robot] allow"
            ));
        }
        w
    }
}

impl Config {
    /// The configuration a file's text gives over the defaults, checked as
    /// [`Config::resolve`] checks a file, without the environment, flags or the files it
    /// names (a token file is not read): for tools that check a file, and the fuzzer.
    pub fn from_file_text(text: &str, path: &Path) -> Result<Config, ConfigError> {
        let mut cfg = Config::defaults(&|_| None);
        let layer = parse_file(text, path)?;
        layer.check(&|k| format!("{}: {k}", path.display()))?;
        layer.apply(&mut cfg, &mut None);
        Ok(cfg)
    }
}

fn parse_file(text: &str, path: &Path) -> Result<Layer, ConfigError> {
    toml::from_str(text).map_err(|e| ConfigError::File {
        path: path.to_owned(),
        message: e.to_string().trim_end().to_owned(),
    })
}

impl ServeArgs {
    /// Resolves the configuration from these flags, the process environment and the file.
    pub fn load(&self) -> Result<Config, ConfigError> {
        Config::resolve(self, &|k| std::env::var(k).ok())
    }
}

#[cfg(test)]
mod tests;
