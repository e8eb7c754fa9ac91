//! The MT-PS-CNN family's weights, read from its ONNX graph: the graph is checked to be the
//! family (a 1x1x1 convolution, inter-frame then intra-frame blocks, a max over frames, a
//! 1x1 head, LeakyReLU(0.1) between them) and each convolution's weights are laid out as
//! the matrices [`Conv`] multiplies by. Anything else is `None`: tract runs it.

use tract_onnx::pb;

/// ONNX's code for float32.
const FLOAT: i32 = 1;
/// The family's LeakyReLU slope.
pub(super) const SLOPE: f32 = 0.1;

/// One convolution as matrices: tap `t` multiplies a `cin`-wide row of features by the
/// `cin x cout` matrix `w[t * cin * cout ..]` (row-major, input channel by output channel).
#[derive(Clone, Debug)]
pub(super) struct Conv {
    pub cin: usize,
    pub cout: usize,
    /// Number of taps (1, M, or N x N in row-major order of the kernel).
    pub taps: usize,
    pub w: Vec<f32>,
    pub b: Vec<f32>,
}

impl Conv {
    /// The matrix of tap `t`.
    pub fn tap(&self, t: usize) -> &[f32] {
        let n = self.cin * self.cout;
        &self.w[t * n..(t + 1) * n]
    }
}

/// The network: `initial`, `frames` inter-frame blocks, `spatial` intra-frame blocks (in
/// that order, the paper's `T-IRFE-IAFE`), the three head convolutions.
#[derive(Clone, Debug)]
pub(super) struct Weights {
    pub width: usize,
    /// Inter-frame kernel length M (odd).
    pub m: usize,
    /// Intra-frame kernel side N (odd).
    pub n: usize,
    /// The frame axis wraps around (contract v2); zeros otherwise (v1).
    pub circular: bool,
    /// The lighting map is `lights * mask` (the paper's masked map); `lights` otherwise.
    pub masked: bool,
    pub initial: Conv,
    pub frames: Vec<Conv>,
    pub spatial: Vec<Conv>,
    pub head: [Conv; 3],
}

impl Weights {
    /// Spatial receptive radius in pixels.
    pub fn radius(&self) -> usize {
        self.spatial.len() * (self.n / 2)
    }

    /// Reads `proto` as the family with the card's `masked` flag, or says why it is not.
    pub fn from_proto(proto: &pb::ModelProto, masked: bool) -> Result<Weights, String> {
        let graph = proto.graph.as_ref().ok_or("no graph")?;
        let allowed = [
            "Conv",
            "LeakyRelu",
            "ReduceMax",
            "Mul",
            "Add",
            "Div",
            "Concat",
            "Slice",
            "Transpose",
            "Unsqueeze",
            "ReduceL2",
            "Constant",
            "Pad",
        ];
        if let Some(n) = graph
            .node
            .iter()
            .find(|n| !allowed.contains(&n.op_type.as_str()))
        {
            return Err(format!("operator {} is not the family's", n.op_type));
        }
        for n in graph.node.iter().filter(|n| n.op_type == "LeakyRelu") {
            let alpha = attr(n, "alpha").map_or(0.01, |a| a.f);
            if (alpha - SLOPE).abs() > 1e-6 {
                return Err(format!("LeakyRelu slope {alpha}, the family's is {SLOPE}"));
            }
        }
        let convs: Vec<&pb::NodeProto> =
            graph.node.iter().filter(|n| n.op_type == "Conv").collect();
        let relus = graph
            .node
            .iter()
            .filter(|n| n.op_type == "LeakyRelu")
            .count();
        let maxes = graph
            .node
            .iter()
            .filter(|n| n.op_type == "ReduceMax")
            .count();
        if convs.len() < 4 || relus != convs.len() - 1 || maxes != 1 {
            return Err(format!(
                "{} convolutions, {relus} activations and {maxes} maxima do not make the family",
                convs.len()
            ));
        }
        let mut read = Vec::with_capacity(convs.len());
        for node in &convs {
            read.push(conv(graph, node)?);
        }
        let (initial, kernel) = &read[0];
        if kernel.as_slice() != [1, 1, 1] || initial.cin != 6 {
            return Err("the first convolution is not 1x1x1 over 6 channels".into());
        }
        let width = initial.cout;
        let head: Vec<&(Conv, Vec<usize>)> = read[read.len() - 3..].iter().collect();
        let mut frames = Vec::new();
        let mut spatial = Vec::new();
        let (mut m, mut n) = (1, 1);
        for (c, k) in &read[1..read.len() - 3] {
            if c.cin != width || c.cout != width || k.len() != 3 {
                return Err("a block is not width x width in 3-D".into());
            }
            match k.as_slice() {
                [km, 1, 1] if *km > 1 && spatial.is_empty() => {
                    m = *km;
                    frames.push(c.clone());
                }
                [1, kh, kw] if kh == kw && *kh > 1 => {
                    n = *kh;
                    spatial.push(c.clone());
                }
                other => {
                    return Err(format!(
                        "block kernel {other:?} out of the T-IRFE-IAFE order"
                    ));
                }
            }
        }
        if frames.iter().any(|c| c.taps != m) || spatial.iter().any(|c| c.taps != n * n) {
            return Err("blocks of one kind differ in kernel size".into());
        }
        // Intra-frame blocks pad N // 2 zeros on every side ("same").
        let same = [
            0,
            (n / 2) as i64,
            (n / 2) as i64,
            0,
            (n / 2) as i64,
            (n / 2) as i64,
        ];
        let spatial_nodes = &convs[1 + frames.len()..1 + frames.len() + spatial.len()];
        if spatial_nodes
            .iter()
            .any(|c| attr(c, "pads").is_none_or(|a| a.ints != same))
        {
            return Err("an intra-frame block does not pad N // 2 zeros".into());
        }
        let head_ok = head.iter().all(|(_, k)| k.as_slice() == [1, 1])
            && head[0].0.cin == width
            && head[1].0.cin == head[0].0.cout
            && head[2].0.cin == head[1].0.cout
            && head[2].0.cout == 3;
        if !head_ok {
            return Err("the head is not three 1x1 convolutions to 3 channels".into());
        }
        // Zero frame padding sits in the Conv (v1); circular padding is Concat and Slice
        // around a Conv without padding (v2).
        let frame_pads = convs[1..=frames.len()]
            .iter()
            .map(|c| attr(c, "pads").map_or(0, |a| a.ints.first().copied().unwrap_or(0)))
            .collect::<Vec<_>>();
        let circular = frame_pads.iter().all(|&p| p == 0);
        if !circular && frame_pads.iter().any(|&p| p != (m / 2) as i64) {
            return Err("inter-frame padding is neither circular nor M // 2 zeros".into());
        }
        Ok(Weights {
            width,
            m,
            n,
            circular: circular || frames.is_empty(),
            masked,
            initial: initial.clone(),
            frames,
            spatial,
            head: [head[0].0.clone(), head[1].0.clone(), head[2].0.clone()],
        })
    }
}

fn attr<'a>(node: &'a pb::NodeProto, name: &str) -> Option<&'a pb::AttributeProto> {
    node.attribute.iter().find(|a| a.name == name)
}

/// One Conv node's weights as tap matrices, and its kernel shape.
fn conv(graph: &pb::GraphProto, node: &pb::NodeProto) -> Result<(Conv, Vec<usize>), String> {
    for (name, want) in [("group", 1), ("strides", 1), ("dilations", 1)] {
        if let Some(a) = attr(node, name)
            && (a.i > 1 || a.ints.iter().any(|&v| v != want))
        {
            return Err(format!("Conv {name} other than {want}"));
        }
    }
    let weight = initializer(graph, node.input.get(1).ok_or("Conv without weights")?)?;
    let bias = initializer(graph, node.input.get(2).ok_or("Conv without bias")?)?;
    let dims: Vec<usize> = weight.0.iter().map(|&d| d as usize).collect();
    if dims.len() < 3 || bias.1.len() != dims[0] {
        return Err("Conv weights and bias do not fit".into());
    }
    let (cout, cin) = (dims[0], dims[1]);
    let kernel = dims[2..].to_vec();
    let taps: usize = kernel.iter().product();
    // ONNX: [cout][cin][taps]; here: [tap][cin][cout].
    let mut w = vec![0.0; taps * cin * cout];
    for o in 0..cout {
        for i in 0..cin {
            for t in 0..taps {
                w[(t * cin + i) * cout + o] = weight.1[(o * cin + i) * taps + t];
            }
        }
    }
    let c = Conv {
        cin,
        cout,
        taps,
        w,
        b: bias.1,
    };
    Ok((c, kernel))
}

/// A float32 initializer (or Constant node) by name: dimensions and values.
fn initializer(graph: &pb::GraphProto, name: &str) -> Result<(Vec<i64>, Vec<f32>), String> {
    let t = graph
        .initializer
        .iter()
        .find(|t| t.name == name)
        .or_else(|| {
            graph
                .node
                .iter()
                .find(|n| n.op_type == "Constant" && n.output.iter().any(|o| o == name))
                .and_then(|n| attr(n, "value"))
                .and_then(|a| a.t.as_ref())
        })
        .ok_or_else(|| format!("{name} is not a constant"))?;
    if t.data_type != FLOAT {
        return Err(format!("{name} is not float32"));
    }
    let len: i64 = t.dims.iter().product();
    let values: Vec<f32> = if !t.raw_data.is_empty() {
        t.raw_data
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect()
    } else {
        t.float_data.clone()
    };
    if values.len() as i64 != len {
        return Err(format!("{name} holds {} of {len} values", values.len()));
    }
    Ok((t.dims.clone(), values))
}
