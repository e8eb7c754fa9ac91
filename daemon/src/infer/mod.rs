//! Remote inference: the network evaluated by an inference server the site already runs
//! (Triton, KServe, MLServer, OpenVINO Model Server) over the Open Inference Protocol's REST
//! binding, with the same preprocessing, order, tiling and masks as the local network
//! ([`rig_solve::Cnn::with_evaluator`]).
//!
//! # Layout
//! - [`protocol`]: the wire format (JSON and the binary tensor extension), the metadata check.
//! - [`remote`]: [`RemoteNetwork`], the client.
//! - [`health`]: [`RemoteHealth`], what the daemon shows of the server; [`health::Failure`].
//! - [`solver`]: [`RemoteCnn`], the remote CNN with its fallback; [`Computed`], where the
//!   normals were computed.
//! - this file: [`RemoteConfig`], the `[remote]` table and `rigd reconstruct`'s flags, and
//!   [`Fallback`].

pub mod health;
pub mod protocol;
pub mod remote;
pub mod solver;

use std::fmt;
use std::path::PathBuf;
use std::str::FromStr;
use std::time::Duration;

use serde::Deserialize;

use crate::errors::ReadFileError;

pub use self::health::RemoteHealth;
pub use self::protocol::Encoding;
pub use self::remote::{RemoteNetwork, RemoteOptions};
pub use self::solver::{Computed, RemoteCnn};

/// Longest one request may take unless configured.
pub const DEFAULT_TIMEOUT: Duration = Duration::from_secs(30);
/// The model's name on the server unless configured (`deploy/triton`, `deploy/kserve`).
pub const DEFAULT_MODEL: &str = "mtpscnn";

/// What a capture's CNN reconstruction does when the server fails.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Fallback {
    /// Run the same model in-process (slower; the same normals).
    #[default]
    Local,
    /// Woodham's least squares.
    Ls,
    /// Robust least squares.
    Robust,
    /// None: the reconstruction fails with the server's error.
    None,
}

impl fmt::Display for Fallback {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Fallback::Local => "local",
            Fallback::Ls => "ls",
            Fallback::Robust => "robust",
            Fallback::None => "none",
        })
    }
}

impl FromStr for Fallback {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "local" => Ok(Fallback::Local),
            "ls" => Ok(Fallback::Ls),
            "robust" => Ok(Fallback::Robust),
            "none" => Ok(Fallback::None),
            _ => Err(format!("fallback {s:?}: local, ls, robust or none")),
        }
    }
}

/// The configuration file's `[remote]` table: only `url` is required.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RemoteConfig {
    /// `http://host:8000` or `https://...`: the server's REST endpoint.
    pub url: String,
    /// The model's name on the server (default `mtpscnn`).
    #[serde(default)]
    pub model: Option<String>,
    /// The model's version (default: the server's choice).
    #[serde(default)]
    pub version: Option<String>,
    /// Longest one request may take (default `30s`).
    #[serde(default, deserialize_with = "crate::durations::duration")]
    pub timeout: Option<Duration>,
    /// The server's bearer token; the environment variable `RIGD_REMOTE_TOKEN` overrides it.
    #[serde(default)]
    pub token: Option<String>,
    /// A file holding the server's bearer token instead (systemd credentials suit it).
    #[serde(default)]
    pub token_file: Option<PathBuf>,
    /// A PEM file of the certificate authority to trust for `https` (a private CA).
    #[serde(default)]
    pub ca: Option<PathBuf>,
    /// `binary` (the default) or `json`.
    #[serde(default)]
    pub encoding: Option<Encoding>,
    /// What to do when the server fails: `local` (the default), `ls`, `robust` or `none`.
    #[serde(default)]
    pub fallback: Option<Fallback>,
}

impl RemoteConfig {
    /// A table with `url` and every other key at its default.
    pub fn new(url: impl Into<String>) -> RemoteConfig {
        RemoteConfig {
            url: url.into(),
            model: None,
            version: None,
            timeout: None,
            token: None,
            token_file: None,
            ca: None,
            encoding: None,
            fallback: None,
        }
    }

    /// Checks what can be checked without reading files or the network.
    pub fn check(&self) -> Result<(), String> {
        if !(self.url.starts_with("http://") || self.url.starts_with("https://")) {
            return Err(format!(
                "url {:?} must start with http:// or https://",
                self.url
            ));
        }
        if self.token.is_some() && self.token_file.is_some() {
            return Err("token and token_file are both set: keep one".into());
        }
        if self
            .model
            .as_deref()
            .is_some_and(|m| m.is_empty() || m.contains('/'))
        {
            return Err(format!("model {:?} is not a model name", self.model));
        }
        if let Some(t) = self.timeout
            && t < Duration::from_millis(100)
        {
            return Err(format!(
                "timeout {} is under 100ms",
                humantime::format_duration(t)
            ));
        }
        Ok(())
    }

    /// The fallback in use.
    pub fn fallback(&self) -> Fallback {
        self.fallback.unwrap_or_default()
    }

    /// The client's options: reads the token (`token_file`, else `token`) and the CA.
    pub fn options(&self) -> Result<RemoteOptions, ReadFileError> {
        let token = match &self.token_file {
            Some(p) => Some(
                std::fs::read_to_string(p)
                    .map_err(|e| ReadFileError::new("remote token_file", p, e))?
                    .trim()
                    .to_owned(),
            ),
            None => self.token.clone().filter(|t| !t.is_empty()),
        };
        let ca_pem = match &self.ca {
            Some(p) => Some(std::fs::read(p).map_err(|e| ReadFileError::new("remote ca", p, e))?),
            None => None,
        };
        Ok(RemoteOptions {
            url: self.url.clone(),
            model: self.model.clone().unwrap_or_else(|| DEFAULT_MODEL.into()),
            version: self.version.clone(),
            timeout: self.timeout.unwrap_or(DEFAULT_TIMEOUT),
            token,
            ca_pem,
            encoding: self.encoding.unwrap_or_default(),
        })
    }
}
