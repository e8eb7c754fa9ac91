//! [`RemoteCnn`]: the CNN on an inference server, with the fallback the configuration names,
//! and [`Computed`], where a reconstruction's normals were computed. `rigd serve`'s solver
//! set and `rigd reconstruct` both reconstruct through it.

use std::path::Path;
use std::sync::Arc;

use rig_diligent::Stack;
use rig_solve::nearfield::{self, Reconstruction};
use rig_solve::{Classical, Cnn, CnnOptions, SolveError, Solver, SolverKind};

use super::{Fallback, RemoteNetwork, RemoteOptions};

/// Where a reconstruction's normals were computed.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Computed {
    /// The solver that produced them: `cnn`, or the classical fallback (`ls`, `robust`).
    pub solver: SolverKind,
    /// `remote: kserve-v2 URL MODEL/VERSION`, `local: native, N threads`, or the fallback
    /// with the server's error (`local fallback: ...`).
    pub inference: String,
}

/// The remote CNN and its fallback.
pub struct RemoteCnn {
    cnn: Cnn,
    network: RemoteNetwork,
    fallback: Fallback,
    /// The solver behind `fallback`; `None` for [`Fallback::None`].
    fallback_solver: Option<Arc<dyn Solver>>,
}

impl std::fmt::Debug for RemoteCnn {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RemoteCnn")
            .field("network", &self.network)
            .field("fallback", &self.fallback)
            .finish_non_exhaustive()
    }
}

impl RemoteCnn {
    /// The network of `local`'s card on the server `options` names. `local` is the model
    /// the server is expected to serve (its card gives the preprocessing, halo and
    /// contract); it also runs the [`Fallback::Local`] fallback.
    pub fn new(
        local: Arc<Cnn>,
        options: RemoteOptions,
        cnn_options: CnnOptions,
        fallback: Fallback,
    ) -> Result<RemoteCnn, SolveError> {
        let expected = local.contract();
        let network = RemoteNetwork::new(options, expected).map_err(SolveError::Remote)?;
        let label = format!("{}/{}", network.options().url, network.options().model);
        let cnn = Cnn::with_evaluator(
            local.card().clone(),
            Box::new(network.clone()),
            Path::new(&label),
            cnn_options,
        )?;
        let fallback_solver: Option<Arc<dyn Solver>> = match fallback {
            Fallback::Local => Some(local),
            Fallback::Ls => Some(Arc::new(Classical::least_squares())),
            Fallback::Robust => Some(Arc::new(Classical::robust())),
            Fallback::None => None,
        };
        Ok(RemoteCnn {
            cnn,
            network,
            fallback,
            fallback_solver,
        })
    }

    /// The client (its health, its metadata check, probes).
    pub fn network(&self) -> &RemoteNetwork {
        &self.network
    }

    /// The fallback in use.
    pub fn fallback(&self) -> Fallback {
        self.fallback
    }

    /// Reconstructs on the server; when the server fails (not the stack), with the fallback.
    /// While the server is known to be down (its last request or probe failed) and there is
    /// a fallback, the fallback runs at once: a hung server would otherwise hold every
    /// capture for the whole timeout. `rigd serve`'s probe brings the server back.
    /// `cancelled` stops it between rounds ([`nearfield::reconstruct_cancellable`]).
    pub fn reconstruct(
        &self,
        stack: &Stack,
        options: &nearfield::Options,
        cancelled: &dyn Fn() -> bool,
    ) -> Result<(Reconstruction, Computed), SolveError> {
        let health = self.network.health().snapshot();
        let remote = match (&self.fallback_solver, health.up) {
            (Some(_), Some(false)) => format!(
                "the inference server is down ({})",
                health.last_error.as_deref().unwrap_or("no answer")
            ),
            _ => match nearfield::reconstruct_cancellable(&self.cnn, stack, options, cancelled) {
                Ok(r) => {
                    return Ok((
                        r,
                        Computed {
                            solver: SolverKind::Cnn,
                            inference: format!("remote: {}", self.cnn.runs_on()),
                        },
                    ));
                }
                Err(SolveError::Remote(m)) => m,
                Err(e) => return Err(e),
            },
        };
        let Some(solver) = &self.fallback_solver else {
            return Err(SolveError::Remote(format!("{remote} (fallback = none)")));
        };
        tracing::warn!(error = %remote, fallback = %self.fallback, "the inference server failed: falling back");
        let r = nearfield::reconstruct_cancellable(solver.as_ref(), stack, options, cancelled)?;
        Ok((
            r,
            Computed {
                solver: solver.kind(),
                inference: format!("{} fallback: {remote}", self.fallback),
            },
        ))
    }
}

impl Solver for RemoteCnn {
    fn kind(&self) -> SolverKind {
        SolverKind::Cnn
    }

    /// The remote pass alone, no fallback: [`RemoteCnn::reconstruct`] is the daemon's path.
    fn solve(&self, stack: &Stack) -> rig_solve::Result<rig_diligent::NormalMap> {
        self.cnn.solve(stack)
    }

    fn solve_near(
        &self,
        stack: &Stack,
        rig: &rig_diligent::RigModel,
        depth: &ndarray::Array2<f32>,
    ) -> rig_solve::Result<rig_diligent::NormalMap> {
        self.cnn.solve_near(stack, rig, depth)
    }
}
