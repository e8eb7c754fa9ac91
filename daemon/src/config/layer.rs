//! [`Layer`]: one source's values (the file, the environment or the flags), every key
//! optional, and how a layer is checked and laid over the [`Config`].
//!
//! Layer's fields are the configuration's keys: the one list the rest derives from. A key's
//! environment variable and flag are named after it ([`env_name`], [`flag_name`]); the
//! tests check that the documentation, `deploy/rigd.toml` and [`ServeArgs`] name the same
//! keys, and that every key's variable is read.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

use serde::Deserialize;

use super::values::{self, ByteSize, CameraSpec, LedsSpec, MaskSpec, RobotConfig, RobotListen};
use super::{Config, ConfigError, ServeArgs};
use crate::capture::InspectionConfig;
use crate::capture::retention::RetentionPolicy;
use crate::hw::camera::sim::SimCameraSettings;
use crate::hw::leds::gpio::GpioConfig;
use crate::hw::sim_faults::SimFaults;
use crate::infer::RemoteConfig;
use rig_solve::SolverKind;

/// Keys that only the file sets: tables.
pub(super) const FILE_ONLY: [&str; 7] = [
    "gpio",
    "inspection",
    "sim_camera",
    "sim_faults",
    "robot",
    "retention",
    "remote",
];

/// Keys without a flag: a token on a command line is visible to every user.
pub(super) const NO_FLAG: [&str; 1] = ["token"];

/// Every key, in the order of [`Layer`]'s fields (as serde reads them).
#[cfg(test)]
pub(super) fn keys() -> &'static [&'static str] {
    /// A deserializer that only records the fields a struct asks for.
    struct Fields(Option<&'static [&'static str]>);
    impl<'de> serde::Deserializer<'de> for &mut Fields {
        type Error = serde::de::value::Error;
        fn deserialize_any<V: serde::de::Visitor<'de>>(
            self,
            _: V,
        ) -> Result<V::Value, Self::Error> {
            Err(serde::de::Error::custom("fields only"))
        }
        fn deserialize_struct<V: serde::de::Visitor<'de>>(
            self,
            _: &'static str,
            fields: &'static [&'static str],
            _: V,
        ) -> Result<V::Value, Self::Error> {
            self.0 = Some(fields);
            Err(serde::de::Error::custom("fields only"))
        }
        serde::forward_to_deserialize_any! {
            bool i8 i16 i32 i64 i128 u8 u16 u32 u64 u128 f32 f64 char str string bytes
            byte_buf option unit unit_struct newtype_struct seq tuple tuple_struct map enum
            identifier ignored_any
        }
    }
    static KEYS: std::sync::OnceLock<&'static [&'static str]> = std::sync::OnceLock::new();
    KEYS.get_or_init(|| {
        let mut f = Fields(None);
        let _ = Layer::deserialize(&mut f);
        f.0.expect("Layer is a struct")
    })
}

/// A key's environment variable: `RIGD_` and the key in capitals.
pub(super) fn env_name(key: &str) -> String {
    format!("RIGD_{}", key.to_ascii_uppercase())
}

/// A key's flag: `--` and the key with dashes; none for [`NO_FLAG`] and [`FILE_ONLY`] keys.
pub(super) fn flag_name(key: &str) -> Option<String> {
    (!NO_FLAG.contains(&key) && !FILE_ONLY.contains(&key))
        .then(|| format!("--{}", key.replace('_', "-")))
}

/// One source's values: everything optional.
#[derive(Clone, Debug, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct Layer {
    listen: Option<SocketAddr>,
    data: Option<PathBuf>,
    #[serde(default, deserialize_with = "values::from_str")]
    robot_listen: Option<RobotListen>,
    #[serde(default, deserialize_with = "values::from_str")]
    camera: Option<CameraSpec>,
    #[serde(default, deserialize_with = "values::from_str")]
    lights: Option<LedsSpec>,
    token: Option<String>,
    token_file: Option<PathBuf>,
    allow_unauthenticated: Option<bool>,
    protect_reads: Option<bool>,
    queue_size: Option<usize>,
    #[serde(default, deserialize_with = "crate::durations::duration")]
    capture_timeout: Option<Duration>,
    #[serde(default, deserialize_with = "values::byte_size")]
    max_request_bytes: Option<ByteSize>,
    #[serde(default, deserialize_with = "values::byte_size")]
    max_upload_bytes: Option<ByteSize>,
    #[serde(default, deserialize_with = "values::byte_size")]
    min_free_bytes: Option<ByteSize>,
    workers: Option<usize>,
    model: Option<PathBuf>,
    #[serde(default, deserialize_with = "values::from_str_any")]
    solver: Option<SolverKind>,
    cnn_flips: Option<bool>,
    calibration: Option<PathBuf>,
    #[serde(default, deserialize_with = "values::from_str")]
    mask: Option<MaskSpec>,
    /// File only: a table.
    gpio: Option<GpioConfig>,
    scene: Option<String>,
    /// File only: a table.
    inspection: Option<InspectionConfig>,
    /// File only: a table.
    sim_camera: Option<SimCameraSettings>,
    /// File only: a table.
    sim_faults: Option<SimFaults>,
    /// File only: a table.
    robot: Option<RobotConfig>,
    /// File only: a table.
    retention: Option<RetentionPolicy>,
    /// File only: a table.
    remote: Option<RemoteConfig>,
}

impl Layer {
    pub(super) fn from_env(env: &dyn Fn(&str) -> Option<String>) -> Result<Layer, ConfigError> {
        fn get<T>(
            env: &dyn Fn(&str) -> Option<String>,
            key: &str,
            parse: impl Fn(&str) -> Result<T, String>,
        ) -> Result<Option<T>, ConfigError> {
            let var = env_name(key);
            match env(&var) {
                None => Ok(None),
                Some(v) if v.is_empty() => Ok(None),
                Some(v) => parse(&v).map(Some).map_err(|message| ConfigError::Invalid {
                    origin: var.clone(),
                    message,
                }),
            }
        }
        fn plain<T: std::str::FromStr>(s: &str) -> Result<T, String>
        where
            T::Err: std::fmt::Display,
        {
            s.parse::<T>().map_err(|e| format!("{s:?}: {e}"))
        }
        Ok(Layer {
            listen: get(env, "listen", plain::<SocketAddr>)?,
            data: get(env, "data", |s| Ok(PathBuf::from(s)))?,
            robot_listen: get(env, "robot_listen", str::parse)?,
            camera: get(env, "camera", str::parse)?,
            lights: get(env, "lights", str::parse)?,
            token: get(env, "token", |s| Ok(s.to_owned()))?,
            token_file: get(env, "token_file", |s| Ok(PathBuf::from(s)))?,
            allow_unauthenticated: get(env, "allow_unauthenticated", plain::<bool>)?,
            protect_reads: get(env, "protect_reads", plain::<bool>)?,
            queue_size: get(env, "queue_size", plain::<usize>)?,
            capture_timeout: get(env, "capture_timeout", crate::durations::parse_duration)?,
            max_request_bytes: get(env, "max_request_bytes", str::parse)?,
            max_upload_bytes: get(env, "max_upload_bytes", str::parse)?,
            min_free_bytes: get(env, "min_free_bytes", str::parse)?,
            workers: get(env, "workers", plain::<usize>)?,
            model: get(env, "model", |s| Ok(PathBuf::from(s)))?,
            solver: get(env, "solver", |s| s.parse().map_err(|e| format!("{e}")))?,
            cnn_flips: get(env, "cnn_flips", plain::<bool>)?,
            calibration: get(env, "calibration", |s| Ok(PathBuf::from(s)))?,
            mask: get(env, "mask", str::parse)?,
            gpio: None,
            inspection: None,
            sim_camera: None,
            sim_faults: None,
            robot: None,
            retention: None,
            remote: None,
            scene: get(env, "scene", |s| Ok(s.to_owned()))?,
        })
    }

    pub(super) fn from_args(a: &ServeArgs) -> Layer {
        Layer {
            listen: a.listen,
            data: a.data.clone(),
            robot_listen: a.robot_listen,
            camera: a.camera.clone(),
            lights: a.lights.clone(),
            token: None,
            token_file: a.token_file.clone(),
            allow_unauthenticated: a.allow_unauthenticated.then_some(true),
            protect_reads: a.protect_reads.then_some(true),
            queue_size: a.queue_size,
            capture_timeout: a.capture_timeout,
            max_request_bytes: a.max_request_bytes,
            max_upload_bytes: a.max_upload_bytes,
            min_free_bytes: a.min_free_bytes,
            workers: a.workers,
            model: a.model.clone(),
            solver: a.solver,
            cnn_flips: a.cnn_flips.then_some(true),
            calibration: a.calibration.clone(),
            mask: a.mask.clone(),
            gpio: None,
            inspection: None,
            sim_camera: None,
            sim_faults: None,
            robot: None,
            retention: None,
            remote: None,
            scene: a.scene.clone(),
        }
    }

    /// Checks ranges; `origin` names a key as this source calls it.
    pub(super) fn check(&self, origin: &dyn Fn(&str) -> String) -> Result<(), ConfigError> {
        let bad = |key: &str, message: String| {
            Err(ConfigError::Invalid {
                origin: origin(key),
                message,
            })
        };
        if let Some(n) = self.queue_size
            && !(1..=1024).contains(&n)
        {
            return bad("queue_size", format!("{n} is outside 1..=1024"));
        }
        if let Some(n) = self.workers
            && !(1..=64).contains(&n)
        {
            return bad("workers", format!("{n} is outside 1..=64"));
        }
        if let Some(d) = self.capture_timeout
            && (d < Duration::from_millis(100) || d > Duration::from_secs(3600))
        {
            return bad(
                "capture_timeout",
                format!("{} is outside 100ms..=1h", humantime::format_duration(d)),
            );
        }
        for (key, v) in [
            ("max_request_bytes", self.max_request_bytes),
            ("max_upload_bytes", self.max_upload_bytes),
        ] {
            if v == Some(ByteSize(0)) {
                return bad(key, "must be more than 0 bytes".into());
            }
        }
        if let Some(t) = &self.token {
            check_token(t).or_else(|m| bad("token", m))?;
        }
        if let Some(g) = &self.gpio {
            g.check().or_else(|e| bad("gpio", e.to_string()))?;
        }
        if let Some(c) = &self.sim_camera {
            c.check().or_else(|m| bad("sim_camera", m))?;
        }
        if let Some(f) = &self.sim_faults {
            f.check().or_else(|m| bad("sim_faults", m))?;
        }
        if let Some(r) = &self.robot {
            r.check().or_else(|m| bad("robot", m))?;
        }
        if let Some(r) = &self.retention {
            r.check().or_else(|m| bad("retention", m))?;
        }
        if let Some(r) = &self.remote {
            r.check().or_else(|m| bad("remote", m))?;
        }
        Ok(())
    }

    /// Lays `self` over `cfg`. Every field is named here (no `..`): a new key that is not
    /// applied does not compile.
    pub(super) fn apply(self, cfg: &mut Config, token_origin: &mut Option<TokenSource>) {
        let Layer {
            listen,
            data,
            robot_listen,
            camera,
            lights,
            token,
            token_file,
            allow_unauthenticated,
            protect_reads,
            queue_size,
            capture_timeout,
            max_request_bytes,
            max_upload_bytes,
            min_free_bytes,
            workers,
            model,
            solver,
            cnn_flips,
            calibration,
            mask,
            gpio,
            scene,
            inspection,
            sim_camera,
            sim_faults,
            robot,
            retention,
            remote,
        } = self;
        fn set<T>(to: &mut T, v: Option<T>) {
            if let Some(v) = v {
                *to = v;
            }
        }
        set(&mut cfg.listen, listen);
        set(&mut cfg.data, data);
        set(&mut cfg.robot_listen, robot_listen.map(|r| r.0));
        set(&mut cfg.camera, camera);
        set(&mut cfg.lights, lights);
        set(&mut cfg.allow_unauthenticated, allow_unauthenticated);
        set(&mut cfg.protect_reads, protect_reads);
        set(&mut cfg.queue_size, queue_size);
        set(&mut cfg.capture_timeout, capture_timeout);
        set(&mut cfg.max_request_bytes, max_request_bytes.map(|b| b.0));
        set(&mut cfg.max_upload_bytes, max_upload_bytes.map(|b| b.0));
        set(&mut cfg.min_free_bytes, min_free_bytes.map(|b| b.0));
        set(&mut cfg.workers, workers);
        set(&mut cfg.model, model.map(Some));
        set(&mut cfg.solver, solver);
        set(&mut cfg.cnn_flips, cnn_flips);
        set(&mut cfg.calibration, calibration.map(Some));
        set(&mut cfg.mask, mask.map(Some));
        set(&mut cfg.gpio, gpio);
        set(&mut cfg.scene, scene);
        set(&mut cfg.inspection, inspection);
        set(&mut cfg.sim_camera, sim_camera);
        set(&mut cfg.sim_faults, sim_faults);
        set(&mut cfg.robot, robot);
        set(&mut cfg.retention, retention);
        set(&mut cfg.remote, remote.map(Some));
        // Within one source a token file wins over a token; a later source wins over both.
        if let Some(f) = token_file {
            *token_origin = Some(TokenSource::File(f));
        } else if let Some(t) = token {
            *token_origin = Some(TokenSource::Value(t));
        }
    }
}

pub(super) enum TokenSource {
    Value(String),
    File(PathBuf),
}

pub(super) fn check_token(t: &str) -> Result<(), String> {
    if t.len() < 16 {
        return Err("the token must be at least 16 characters".into());
    }
    if t.chars().any(|c| c.is_whitespace() || c.is_control()) {
        return Err("the token may not hold spaces or control characters".into());
    }
    Ok(())
}
