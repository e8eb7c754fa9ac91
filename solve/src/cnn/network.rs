//! The ONNX network through tract: the contract check on the graph, one optimised plan per
//! input shape, and running it on every core.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use ndarray::{Array4, Array5, ArrayD};
use tract_linalg::multithread::Executor;
use tract_onnx::pb;
use tract_onnx::pb::tensor_shape_proto::dimension::Value as Dim;
use tract_onnx::pb::type_proto::Value as TypeValue;
use tract_onnx::prelude::*;
use tract_onnx::tract_core::runtime::RunOptions;

use super::card::Contract;
use super::evaluate::Evaluate;
use crate::error::{Result, SolveError};

/// The opset the contract fixes.
pub const OPSET: i64 = 17;
/// ONNX's code for float32.
const FLOAT: i32 = 1;
/// Plans kept at most; past this the cache is emptied (shapes repeat in practice).
const MAX_PLANS: usize = 16;

/// A value of the contract: name, rank, fixed dimensions (axis, size).
type ValueSpec = (&'static str, usize, &'static [(usize, i64)]);

/// Inputs of `contract` in their table order: `lights` is `[B, Q, 3]` under v1 and
/// `[B, Q, 3, H, W]` under v2.
fn inputs(contract: Contract) -> [ValueSpec; 3] {
    let lights_rank = if contract.per_pixel_lights() { 5 } else { 3 };
    [
        ("images", 5, &[(2, 3)]),
        ("lights", lights_rank, &[(2, 3)]),
        ("mask", 4, &[(1, 1)]),
    ]
}
/// The output of the contract.
const OUTPUT: ValueSpec = ("normals", 4, &[(1, 3)]);

type Plan = Arc<TypedRunnableModel>;

/// A loaded, checked network with its plan cache. `Send + Sync`: plans are shared, each run
/// has its own state.
pub struct Network {
    path: PathBuf,
    contract: Contract,
    model: InferenceModel,
    /// Position of `images`, `lights` and `mask` among the model's inputs.
    slots: [usize; 3],
    plans: Mutex<HashMap<(usize, usize, usize), Plan>>,
    executor: Executor,
    threads: usize,
}

impl std::fmt::Debug for Network {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Network")
            .field("path", &self.path)
            .field("threads", &self.threads)
            .finish_non_exhaustive()
    }
}

impl Network {
    /// Parses `onnx` (named `path` in errors), checks it against `version` of the contract
    /// and prepares a `threads`-thread executor for its matrix products.
    pub fn load(onnx: &[u8], path: &Path, threads: usize, version: Contract) -> Result<Network> {
        let framework = tract_onnx::onnx();
        let proto = framework
            .proto_model_for_read(&mut &onnx[..])
            .map_err(|e| contract(path, format!("not an ONNX model: {e:#}")))?;
        check_graph(&proto, path, version)?;
        let model = framework
            .model_for_proto_model(&proto)
            .map_err(|e| SolveError::tract(&format!("loading {}", path.display()), e))?;
        let mut slots = [usize::MAX; 3];
        for (i, outlet) in model
            .input_outlets()
            .map_err(|e| SolveError::tract("inputs", e))?
            .iter()
            .enumerate()
        {
            let name = &model.node(outlet.node).name;
            if let Some(j) = inputs(version).iter().position(|(n, _, _)| n == name) {
                slots[j] = i;
            }
        }
        if slots.contains(&usize::MAX) {
            return Err(contract(
                path,
                "tract does not see the inputs the graph declares",
            ));
        }
        let threads = threads.max(1);
        Ok(Network {
            path: path.to_path_buf(),
            contract: version,
            model,
            slots,
            plans: Mutex::new(HashMap::new()),
            executor: Executor::multithread(threads),
            threads,
        })
    }

    /// The contract the graph was checked against.
    pub fn contract(&self) -> Contract {
        self.contract
    }

    /// The shape of `lights` for `q` images of `h` x `w` (B = 1).
    pub fn lights_shape(&self, q: usize, h: usize, w: usize) -> Vec<usize> {
        super::evaluate::lights_shape(self.contract, q, h, w)
    }

    /// Threads used for the matrix products.
    pub fn threads(&self) -> usize {
        self.threads
    }

    /// Number of plans in the cache.
    pub fn cached_plans(&self) -> usize {
        self.plans.lock().expect("plan cache poisoned").len()
    }

    /// The optimised plan for `q` images of `h` x `w` (B = 1), built on first use.
    pub fn plan(&self, q: usize, h: usize, w: usize) -> Result<Plan> {
        if let Some(p) = self
            .plans
            .lock()
            .expect("plan cache poisoned")
            .get(&(q, h, w))
        {
            return Ok(p.clone());
        }
        let started = std::time::Instant::now();
        let shapes: [Vec<usize>; 3] = [
            vec![1, q, 3, h, w],
            self.lights_shape(q, h, w),
            vec![1, 1, h, w],
        ];
        let mut model = self.model.clone();
        for (slot, shape) in self.slots.iter().zip(shapes) {
            model = model
                .with_input_fact(*slot, f32::fact(shape).into())
                .map_err(|e| SolveError::tract("fixing the input shape", e))?;
        }
        let options = RunOptions {
            executor: Some(self.executor.clone()),
            ..RunOptions::default()
        };
        let plan = model
            .into_optimized()
            .and_then(|m| m.into_runnable_with_options(&options))
            .map_err(|e| SolveError::tract(&format!("optimising for {q} x {h} x {w}"), e))?;
        tracing::debug!(
            q,
            h,
            w,
            ms = started.elapsed().as_millis() as u64,
            "optimised a plan"
        );
        let mut plans = self.plans.lock().expect("plan cache poisoned");
        if plans.len() >= MAX_PLANS {
            plans.clear();
        }
        plans.insert((q, h, w), plan.clone());
        Ok(plan)
    }

    /// Runs the network: `images` 1 x Q x 3 x H x W, `lights` of
    /// [`lights_shape`](Self::lights_shape), `mask` 1 x 1 x H x W; returns normals
    /// 1 x 3 x H x W.
    pub fn run(
        &self,
        images: Array5<f32>,
        lights: ArrayD<f32>,
        mask: Array4<f32>,
    ) -> Result<Array4<f32>> {
        let (_, q, _, h, w) = images.dim();
        let want = self.lights_shape(q, h, w);
        if lights.shape() != want.as_slice() || mask.dim() != (1, 1, h, w) {
            return Err(SolveError::inference(format!(
                "{}: lights {:?} and mask {:?} do not fit images {:?} ({}: lights {want:?})",
                self.path.display(),
                lights.shape(),
                mask.shape(),
                images.shape(),
                self.contract
            )));
        }
        let plan = self.plan(q, h, w)?;
        let mut inputs: [Option<TValue>; 3] = [None, None, None];
        inputs[self.slots[0]] = Some(Tensor::from(images).into());
        inputs[self.slots[1]] = Some(Tensor::from(lights).into());
        inputs[self.slots[2]] = Some(Tensor::from(mask).into());
        let inputs: TVec<TValue> = inputs.into_iter().map(|v| v.expect("three")).collect();
        let out = plan
            .run(inputs)
            .map_err(|e| SolveError::tract("running the network", e))?;
        let normals = out[0]
            .to_plain_array_view::<f32>()
            .map_err(|e| SolveError::tract("reading the output", e))?;
        normals
            .to_owned()
            .into_dimensionality()
            .ok()
            .filter(|a: &Array4<f32>| a.dim() == (1, 3, h, w))
            .ok_or_else(|| {
                SolveError::inference(format!(
                    "{}: output is {:?}, expected [1, 3, {h}, {w}]",
                    self.path.display(),
                    normals.shape()
                ))
            })
    }
}

impl Evaluate for Network {
    fn contract(&self) -> Contract {
        self.contract
    }

    fn describe(&self) -> String {
        format!("tract, {} threads", self.threads)
    }

    fn run(
        &self,
        images: Array5<f32>,
        lights: ArrayD<f32>,
        mask: Array4<f32>,
    ) -> Result<Array4<f32>> {
        Network::run(self, images, lights, mask)
    }
}

fn contract(path: &Path, message: impl Into<String>) -> SolveError {
    SolveError::Contract {
        path: path.to_path_buf(),
        message: message.into(),
    }
}

/// Checks opset, inputs and output of the graph against `version` of `model/CONTRACT.md`.
pub fn check_graph(proto: &pb::ModelProto, path: &Path, version: Contract) -> Result<()> {
    let inputs_spec = inputs(version);
    let opset = proto
        .opset_import
        .iter()
        .find(|o| o.domain.is_empty() || o.domain == "ai.onnx")
        .map(|o| o.version);
    if opset != Some(OPSET) {
        return Err(contract(
            path,
            format!("opset is {opset:?}, the contract fixes {OPSET}"),
        ));
    }
    let graph = proto
        .graph
        .as_ref()
        .ok_or_else(|| contract(path, "the model has no graph"))?;
    // Old exporters list initializers among the inputs; they are not inputs to feed.
    let inputs: Vec<&pb::ValueInfoProto> = graph
        .input
        .iter()
        .filter(|i| !graph.initializer.iter().any(|t| t.name == i.name))
        .collect();
    let names: Vec<&str> = inputs.iter().map(|i| i.name.as_str()).collect();
    let want: Vec<&str> = inputs_spec.iter().map(|(n, _, _)| *n).collect();
    let mut sorted = names.clone();
    sorted.sort_unstable();
    let mut want_sorted = want.clone();
    want_sorted.sort_unstable();
    if sorted != want_sorted {
        return Err(contract(
            path,
            format!("inputs are {names:?}, the contract has {want:?}"),
        ));
    }
    for (name, rank, fixed) in inputs_spec {
        let info = inputs.iter().find(|i| i.name == name).expect("checked");
        check_value(info, rank, fixed, true, path)?;
    }
    if graph.output.len() != 1 || graph.output[0].name != OUTPUT.0 {
        let names: Vec<&str> = graph.output.iter().map(|o| o.name.as_str()).collect();
        return Err(contract(
            path,
            format!("outputs are {names:?}, the contract has [\"normals\"]"),
        ));
    }
    // An output without shape information is accepted; the run checks what comes out.
    check_value(&graph.output[0], OUTPUT.1, OUTPUT.2, false, path)
}

/// Checks a value's element type, rank and fixed dimensions; other dimensions must be
/// dynamic, or 1 for the batch. Without `shape_required` a value without a shape passes.
fn check_value(
    info: &pb::ValueInfoProto,
    rank: usize,
    fixed: &[(usize, i64)],
    shape_required: bool,
    path: &Path,
) -> Result<()> {
    let name = &info.name;
    let Some(TypeValue::TensorType(t)) = info.r#type.as_ref().and_then(|t| t.value.as_ref()) else {
        return Err(contract(path, format!("{name} is not a tensor")));
    };
    if t.elem_type != FLOAT {
        return Err(contract(
            path,
            format!(
                "{name} has element type {}, the contract float32",
                t.elem_type
            ),
        ));
    }
    let dims: Vec<Option<i64>> = t
        .shape
        .as_ref()
        .map(|s| {
            s.dim
                .iter()
                .map(|d| match d.value {
                    Some(Dim::DimValue(v)) => Some(v),
                    _ => None,
                })
                .collect()
        })
        .unwrap_or_default();
    if t.shape.is_none() && !shape_required {
        return Ok(());
    }
    if dims.len() != rank {
        return Err(contract(
            path,
            format!("{name} has rank {}, the contract {rank}", dims.len()),
        ));
    }
    for (i, d) in dims.iter().enumerate() {
        let want = fixed.iter().find(|(a, _)| *a == i).map(|(_, v)| *v);
        match (want, d) {
            (Some(w), Some(v)) if *v != w => {
                return Err(contract(
                    path,
                    format!("{name} has size {v} on axis {i}, the contract {w}"),
                ));
            }
            (Some(w), None) => {
                return Err(contract(
                    path,
                    format!("{name} axis {i} is dynamic, the contract fixes it at {w}"),
                ));
            }
            (None, Some(v)) if i == 0 && *v != 1 => {
                return Err(contract(path, format!("{name} has a fixed batch of {v}")));
            }
            (None, Some(v)) if i > 0 => {
                return Err(contract(
                    path,
                    format!("{name} axis {i} is fixed at {v}, the contract has it dynamic"),
                ));
            }
            _ => {}
        }
    }
    Ok(())
}
