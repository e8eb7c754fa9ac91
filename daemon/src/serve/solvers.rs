//! [`SolverSet`]: the daemon's [`Reconstructor`] over the solvers of [`rig_solve`]: the
//! CNN (the shipped model, or the configured one), least squares and robust least squares.
//!
//! The configured default comes first in [`Reconstructor::solvers`]; a request may name any
//! other. When no model is available the CNN is left out and the default falls back to least
//! squares with a warning, as `rigd reconstruct` does.
//!
//! With `[remote]`, `cnn` runs on the inference server ([`RemoteCnn`]) and falls back as
//! configured; each capture's `versions.inference` says where its normals were computed.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use rig_diligent::Stack;

use crate::capture::{BoxError, Reconstruction, Reconstructor};
use crate::http::Component;
use crate::infer::health::Failure;
use crate::infer::{Computed, Fallback, RemoteCnn, RemoteNetwork, RemoteOptions};
use rig_solve::nearfield;
use rig_solve::{Classical, CnnOptions, Mesh, Solver, SolverKind};

/// The solvers a daemon offers, the default first.
pub struct SolverSet {
    solvers: Vec<Arc<dyn Solver>>,
    model: Option<ModelInfo>,
    warnings: Vec<String>,
    /// The CNN on an inference server (`[remote]`): `cnn` in `solvers` is this one.
    remote: Option<Arc<RemoteCnn>>,
}

/// What the loaded model is, for `/v1/rig` and each capture's versions.
#[derive(Clone, Debug)]
struct ModelInfo {
    source: String,
    sha256: String,
    profile: Option<String>,
    parameters: Option<u64>,
    validation_deg: Option<f64>,
    /// Whether the normals are averaged over the eight flips.
    flips: bool,
    /// Where the local network runs (`tract, N threads`).
    runs_on: String,
}

impl SolverSet {
    /// Loads the model (`model`, else the one embedded in the binary) and orders the solvers
    /// with `default` first. A model that fails its checks is an error, never a fallback.
    pub fn load(default: SolverKind, model: Option<&Path>) -> anyhow::Result<SolverSet> {
        Self::load_with_remote(default, model, None, &CnnOptions::default())
    }

    /// As [`load`](Self::load), with `cnn` on the inference server of `remote` when given:
    /// the local model's card says what the server must serve, and the server's metadata is
    /// checked now. A server that serves another graph is an error; one that does not answer
    /// yet is logged, and checked again by the next probe or before its first request.
    /// `cnn` says how the network runs (subsets, flips), here or on the server.
    pub fn load_with_remote(
        default: SolverKind,
        model: Option<&Path>,
        remote: Option<(RemoteOptions, Fallback)>,
        cnn: &CnnOptions,
    ) -> anyhow::Result<SolverSet> {
        let local = rig_solve::load_cnn(model, cnn)?.map(Arc::new);
        let mut warnings = Vec::new();
        let info = local.as_ref().map(|c| {
            let info = ModelInfo {
                source: c.source().display().to_string(),
                sha256: c.card().onnx_sha256.clone(),
                profile: c.card().profile.clone(),
                parameters: c.card().parameters,
                validation_deg: c.card().validation["mean_angular_error_deg"].as_f64(),
                flips: cnn.flips,
                runs_on: c.runs_on(),
            };
            if c.card().is_untrained() {
                warnings.push(format!("the model {} is untrained", info.source));
            }
            info
        });
        let remote = match (remote, &local) {
            (None, _) => None,
            (Some(_), None) => anyhow::bail!(
                "remote inference needs the model's card: this build has no model, so \
                 configure `model` (the ONNX file the server serves, its card beside it)"
            ),
            (Some((options, fallback)), Some(local)) => {
                let r = RemoteCnn::new(local.clone(), options, cnn.clone(), fallback)?;
                match r.network().check() {
                    Ok(meta) => tracing::info!(
                        server = %r.network().options().url,
                        model = %meta.name,
                        versions = ?meta.versions.unwrap_or_default(),
                        platform = %meta.platform.unwrap_or_default(),
                        "the inference server serves the model's contract"
                    ),
                    Err(e) if e.kind == Failure::Contract => {
                        anyhow::bail!("the inference server's model does not fit: {e}")
                    }
                    // Logged, not a standing warning: `/v1/rig` shows the server's state
                    // as it changes (`remote`, `remote_last_error`).
                    Err(e) => tracing::warn!(
                        error = %e,
                        %fallback,
                        "the inference server does not answer yet: captures use the fallback \
                         (none: they fail) until it does"
                    ),
                }
                Some(Arc::new(r))
            }
        };
        // A model trained on at most N images sees larger stacks as interleaved subsets of N
        // (`CnnOptions::subset`'s default, from the card).
        let cnn: Option<Arc<dyn Solver>> = match (&remote, local) {
            (Some(r), _) => Some(r.clone()),
            (None, Some(c)) => Some(c),
            (None, None) => None,
        };
        let ls: Arc<dyn Solver> = Arc::new(Classical::least_squares());
        let robust: Arc<dyn Solver> = Arc::new(Classical::robust());
        let mut solvers = Vec::new();
        match (default, &cnn) {
            (SolverKind::Cnn, None) => {
                warnings.push(
                    "this build has no model and none is configured: the default solver is \
                     least squares"
                        .into(),
                );
                solvers.extend([ls, robust]);
            }
            (SolverKind::Cnn, Some(c)) => solvers.extend([c.clone(), ls, robust]),
            (SolverKind::Ls, c) => {
                solvers.extend([ls].into_iter().chain(c.clone()).chain([robust]))
            }
            (SolverKind::Robust, c) => {
                solvers.extend([robust].into_iter().chain(c.clone()).chain([ls]))
            }
        }
        Ok(SolverSet {
            solvers,
            model: info,
            warnings,
            remote,
        })
    }

    /// The inference server's client, when `cnn` runs there.
    pub fn remote_network(&self) -> Option<&RemoteNetwork> {
        self.remote.as_ref().map(|r| r.network())
    }

    /// Warnings for the start-up log and `/v1/rig`.
    pub fn warnings(&self) -> &[String] {
        &self.warnings
    }

    /// The model, as `/v1/rig` shows it.
    pub fn component(&self) -> Component {
        let mut c = Component {
            driver: self.solvers[0].kind().to_string(),
            description: String::new(),
            up: true,
            details: Default::default(),
        };
        match &self.model {
            Some(m) => {
                c.description = format!("MT-PS-CNN {}", m.source);
                c.details.insert("onnx_sha256".into(), m.sha256.clone());
                if let Some(p) = &m.profile {
                    c.details.insert("profile".into(), p.clone());
                }
                if let Some(p) = m.parameters {
                    c.details.insert("parameters".into(), p.to_string());
                }
                if let Some(v) = m.validation_deg {
                    c.details
                        .insert("validation_mean_deg".into(), format!("{v:.2}"));
                }
                c.details.insert("cnn_flips".into(), m.flips.to_string());
            }
            None => c.description = "no model: classical solvers only".into(),
        }
        if let Some(r) = &self.remote {
            let h = r.network().health().snapshot();
            let o = r.network().options();
            c.details.insert("remote_url".into(), o.url.clone());
            c.details.insert(
                "remote_model".into(),
                format!("{}/{}", o.model, o.version.as_deref().unwrap_or("latest")),
            );
            let state = match h.up {
                Some(true) => "up",
                Some(false) => "down",
                None => "unknown",
            };
            c.details.insert("remote".into(), state.into());
            if let Some(e) = h.last_error {
                c.details.insert("remote_last_error".into(), e);
            }
            c.details
                .insert("remote_requests".into(), h.requests.to_string());
            c.details
                .insert("remote_fallback".into(), r.fallback().to_string());
            // Captures cannot be reconstructed as configured while the server is down and
            // nothing may stand in for it.
            if self.solvers[0].kind() == SolverKind::Cnn && r.fallback() == Fallback::None {
                c.up = h.up != Some(false);
            }
        }
        c.details.insert(
            "solvers".into(),
            self.solvers
                .iter()
                .map(|s| s.kind().as_str())
                .collect::<Vec<_>>()
                .join(","),
        );
        c
    }
}

impl Reconstructor for SolverSet {
    fn solvers(&self) -> Vec<SolverKind> {
        self.solvers.iter().map(|s| s.kind()).collect()
    }

    fn reconstruct_cancellable(
        &self,
        stack: &Stack,
        solver: Option<SolverKind>,
        cancelled: &dyn Fn() -> bool,
    ) -> Result<Reconstruction, BoxError> {
        self.check_solver(solver)?;
        let kind = solver.unwrap_or_else(|| self.solvers[0].kind());
        let s = self
            .solvers
            .iter()
            .find(|s| s.kind() == kind)
            .ok_or("check_solver lets only offered solvers through")?;
        let started = Instant::now();
        let options = nearfield::Options::default();
        let (rec, computed) = match &self.remote {
            Some(r) if s.kind() == SolverKind::Cnn => r.reconstruct(stack, &options, cancelled)?,
            _ => {
                let inference = match &self.model {
                    Some(m) if s.kind() == SolverKind::Cnn => format!("local: {}", m.runs_on),
                    _ => "local".to_owned(),
                };
                let rec =
                    nearfield::reconstruct_cancellable(s.as_ref(), stack, &options, cancelled)?;
                (
                    rec,
                    Computed {
                        solver: s.kind(),
                        inference,
                    },
                )
            }
        };
        let mut figures = BTreeMap::new();
        figures.insert("solve_s".into(), started.elapsed().as_secs_f64());
        figures.insert("images".into(), stack.len() as f64);
        let mesh = rec
            .depth
            .as_ref()
            .map(|d| Mesh::from_depth(d, &rec.normals, &stack.mask, &rec.camera).to_ply());
        let mut versions = BTreeMap::new();
        versions.insert("solver".into(), computed.solver.to_string());
        versions.insert("inference".into(), computed.inference);
        if computed.solver == SolverKind::Cnn
            && let Some(m) = &self.model
        {
            versions.insert("model".into(), format!("{} sha256:{}", m.source, m.sha256));
        }
        Ok(Reconstruction {
            normals: rec.normals,
            figures,
            versions,
            depth: rec.depth,
            mesh,
            lighting: Some(rec.report),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sphere_stack() -> Stack {
        let (h, w) = (24, 24);
        let lights: Vec<[f32; 3]> = (0..12)
            .map(|k| {
                let a = k as f32 * std::f32::consts::TAU / 12.0;
                let (s, c) = (0.5f32, (1.0f32 - 0.25).sqrt());
                [s * a.cos(), s * a.sin(), c]
            })
            .collect();
        let (normals, mask) = rig_diligent::synthetic::sphere(h, w, 0.8);
        let frames = lights
            .iter()
            .map(|&l| {
                let s = rig_diligent::synthetic::shading(&normals, l);
                ndarray::Array3::from_shape_fn((h, w, 3), |(y, x, _)| 0.5 * s[[y, x]])
            })
            .collect();
        Stack {
            names: (1..=lights.len()).map(|k| format!("{k:03}.png")).collect(),
            intensities: vec![[1.0; 3]; lights.len()],
            lights,
            frames,
            mask,
            dark: None,
            rig: None,
        }
    }

    #[test]
    fn the_default_comes_first_and_every_solver_can_be_named() {
        let set = SolverSet::load(SolverKind::Robust, None).unwrap();
        let names = set.solvers();
        assert_eq!(names[0], SolverKind::Robust);
        assert!(names.contains(&SolverKind::Ls));
        let stack = sphere_stack();
        let r = set.reconstruct(&stack, Some(SolverKind::Ls)).unwrap();
        assert_eq!(r.versions["solver"], "ls");
        assert_eq!(r.normals.dim(), (24, 24, 3));
        // Least squares on a Lambertian sphere is exact up to float rounding.
        let n = r.normals.slice(ndarray::s![12, 12, ..]).to_vec();
        assert!(n[2] > 0.99, "{n:?}");
        if !names.contains(&SolverKind::Cnn) {
            let e = set.reconstruct(&stack, Some(SolverKind::Cnn)).unwrap_err();
            assert!(e.to_string().contains("cnn is not offered"), "{e}");
        }
        let r = set.reconstruct(&stack, None).unwrap();
        assert_eq!(r.versions["solver"], "robust");
    }

    #[test]
    fn the_cnn_is_the_default_when_a_model_is_built_in() {
        let set = SolverSet::load(SolverKind::Cnn, None).unwrap();
        if rig_solve::cnn::EMBEDDED.is_some() {
            assert_eq!(set.solvers()[0], SolverKind::Cnn);
            let c = set.component();
            assert!(c.details["onnx_sha256"].len() == 64, "{c:?}");
            let r = set.reconstruct(&sphere_stack(), None).unwrap();
            assert!(r.versions["model"].contains("sha256:"));
        } else {
            assert_eq!(set.solvers()[0], SolverKind::Ls);
            assert!(!set.warnings().is_empty());
        }
    }

    /// `cnn_flips` reaches the network: the component says so, and the normals are those of
    /// the averaged network, not the plain one.
    #[test]
    fn flips_reach_the_network() {
        if rig_solve::cnn::EMBEDDED.is_none() {
            return;
        }
        let flips = CnnOptions {
            flips: true,
            ..CnnOptions::default()
        };
        let averaged = SolverSet::load_with_remote(SolverKind::Cnn, None, None, &flips).unwrap();
        let plain = SolverSet::load(SolverKind::Cnn, None).unwrap();
        assert_eq!(averaged.component().details["cnn_flips"], "true");
        assert_eq!(plain.component().details["cnn_flips"], "false");
        let stack = sphere_stack();
        let a = averaged.reconstruct(&stack, None).unwrap();
        let p = plain.reconstruct(&stack, None).unwrap();
        let d = (&a.normals - &p.normals)
            .mapv(f32::abs)
            .fold(0.0f32, |m, &v| m.max(v));
        assert!(
            d > 1e-3,
            "the averaged normals equal the plain ones (max difference {d})"
        );
    }

    #[test]
    fn a_broken_model_is_an_error_not_a_fallback() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("m.onnx");
        std::fs::write(&p, b"not onnx").unwrap();
        std::fs::write(dir.path().join("m.json"), b"{}").unwrap();
        assert!(SolverSet::load(SolverKind::Cnn, Some(&p)).is_err());
    }
}
