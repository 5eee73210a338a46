//! The TFLite operators as IR nodes: one method per operator (or family of them), each reading
//! its options and constant inputs in TFLite's layout and emitting the NCHW form (see
//! `import.rs` for the layout rules).

use super::import::{
    Importer, NHWC_AXIS, OpInfo, SUPPORTED_OPS, ir_constant, ir_shape, layout_free,
};
use super::schema::{FusedActivation, Operator, Padding, WindowOptions, options_type};
use crate::error::Result;
use crate::ir::{
    AutoPad, Binary, CoordMode, NearestMode, Op, PadMode, PoolKind, ResizeMode, Tensor, Unary,
    ValueId, Window,
};

impl<'m> Importer<'_, 'm> {
    /// Imports operator `index` (one of [`SUPPORTED_OPS`], else an error naming it).
    pub(super) fn operator(&mut self, index: usize, o: &Operator<'m>) -> Result<()> {
        let info = self.info(index, o)?;
        match info.name {
            "CONV_2D" => {
                let opts = self.opt(&info, o.conv_options())?;
                self.conv(&info, o, &opts, false)
            }
            "DEPTHWISE_CONV_2D" => {
                let opts = self.opt(&info, o.depthwise_options())?;
                self.conv(&info, o, &opts, true)
            }
            "TRANSPOSE_CONV" => {
                let opts = self.opt(&info, o.transpose_conv_options())?;
                self.transpose_conv(&info, o, &opts)
            }
            "AVERAGE_POOL_2D" | "MAX_POOL_2D" => {
                let opts = self.opt(&info, o.pool_options())?;
                let kind = if info.name == "MAX_POOL_2D" {
                    PoolKind::Max
                } else {
                    PoolKind::Average {
                        count_include_pad: false,
                    }
                };
                let x = self.runtime(self.input(&info, o, 0)?, index, "input")?;
                let window = window(&opts, opts.filter);
                self.emit(
                    &info,
                    o,
                    Op::Pool { kind, window },
                    vec![Some(x)],
                    opts.activation,
                )
            }
            "FULLY_CONNECTED" => self.fully_connected(&info, o),
            "ADD" | "SUB" | "MUL" | "DIV" | "PRELU" => {
                // (PRELU's slope, alpha, broadcasts to the input as a binary operand does; it
                // has no options and no fused activation)
                let (binary, ty) = match info.name {
                    "ADD" => (Binary::Add, Some(options_type::ADD)),
                    "SUB" => (Binary::Sub, Some(options_type::SUB)),
                    "MUL" => (Binary::Mul, Some(options_type::MUL)),
                    "DIV" => (Binary::Div, Some(options_type::DIV)),
                    _ => (Binary::PRelu, None),
                };
                let act = match ty {
                    Some(ty) => self.opt(&info, o.fused_activation(ty))?,
                    None => FusedActivation::None,
                };
                let (a, b) = (self.input(&info, o, 0)?, self.input(&info, o, 1)?);
                let rank = self.shape(a)?.len().max(self.shape(b)?.len());
                let a = self.operand(&info, a, rank)?;
                let b = self.operand(&info, b, rank)?;
                self.emit(&info, o, Op::Binary(binary), vec![Some(a), Some(b)], act)
            }
            "STRIDED_SLICE" => self.strided_slice(&info, o),
            "SPLIT" | "SPLIT_V" => self.split(&info, o),
            "CONCATENATION" => self.concatenation(&info, o, index),
            "MEAN" | "REDUCE_MAX" => self.reduce(&info, o, index),
            "RESHAPE" | "SQUEEZE" => self.reshape(&info, o),
            "PAD" | "PADV2" => self.pad(&info, o),
            "RESIZE_BILINEAR" | "RESIZE_NEAREST_NEIGHBOR" => self.resize(&info, o),
            "SOFTMAX" => self.softmax(&info, o, index),
            "LOGISTIC" | "TANH" | "RELU" | "LEAKY_RELU" | "HARD_SWISH" | "ELU" | "GELU"
            | "QUANTIZE" => {
                let op = match info.name {
                    "LOGISTIC" => Op::Unary(Unary::Sigmoid),
                    "TANH" => Op::Unary(Unary::Tanh),
                    "RELU" => Op::Unary(Unary::Relu),
                    "LEAKY_RELU" => Op::Unary(Unary::LeakyRelu {
                        alpha: self.opt(&info, o.leaky_alpha())?,
                    }),
                    "HARD_SWISH" => Op::Unary(Unary::HardSwish),
                    "ELU" => Op::Unary(Unary::Elu { alpha: 1.0 }),
                    "GELU" => Op::Unary(Unary::Gelu {
                        tanh: self.opt(&info, o.gelu_approximate())?,
                    }),
                    // the float graph carries real values: a requantization is a copy
                    _ => Op::Identity,
                };
                let x = self.runtime(self.input(&info, o, 0)?, index, "input")?;
                self.emit(&info, o, op, vec![Some(x)], FusedActivation::None)
            }
            "RELU6" | "RELU_N1_TO_1" => {
                let act = if info.name == "RELU6" {
                    FusedActivation::Relu6
                } else {
                    FusedActivation::ReluN1To1
                };
                let x = self.runtime(self.input(&info, o, 0)?, index, "input")?;
                self.emit(&info, o, Op::Identity, vec![Some(x)], act)
            }
            "DEQUANTIZE" => self.dequantize_op(&info, o, index),
            _ => Err(self.unsupported(
                &info,
                format!(
                    "nfc imports these TFLite operators: {}",
                    SUPPORTED_OPS.join(", ")
                ),
            )),
        }
    }

    /// CONCATENATION along a TFLite axis, as a Concat of the NCHW axis.
    fn concatenation(&mut self, info: &OpInfo, o: &Operator<'m>, index: usize) -> Result<()> {
        let act = self.opt(info, o.fused_activation(options_type::CONCATENATION))?;
        if act != FusedActivation::None {
            return Err(self.unsupported(
                info,
                "a fused activation on CONCATENATION: TFLite's float kernel ignores it, so which result is meant is not clear; apply the activation as its own operator",
            ));
        }
        let first = self.input(info, o, 0)?;
        let rank = self.shape(first)?.len();
        let axis = self.axis(info, self.opt(info, o.concat_axis())? as i64, rank)?;
        let inputs = o
            .inputs
            .clone()
            .into_iter()
            .map(|t| self.runtime(t, index, "input").map(Some))
            .collect::<Result<Vec<_>>>()?;
        self.emit(info, o, Op::Concat { axis: axis as i64 }, inputs, act)
    }

    /// MEAN and REDUCE_MAX over the constant axes (TFLite's axes as the IR's), keeping the
    /// dimensions as the options say.
    fn reduce(&mut self, info: &OpInfo, o: &Operator<'m>, index: usize) -> Result<()> {
        let x_t = self.input(info, o, 0)?;
        let rank = self.shape(x_t)?.len();
        let axes = self.required_constant(info, self.input(info, o, 1)?, "axes")?;
        let mut ir_axes = axes
            .to_i64_vec()
            .into_iter()
            .map(|a| self.axis(info, a, rank).map(|a| a as i64))
            .collect::<Result<Vec<_>>>()?;
        ir_axes.sort_unstable();
        let x = self.runtime(x_t, index, "input")?;
        let axes = self
            .g
            .add_constant("mean_axes", Tensor::i64(vec![ir_axes.len()], ir_axes));
        let keepdims = self.opt(info, o.keep_dims())?;
        let op = if info.name == "MEAN" {
            Op::ReduceMean {
                keepdims,
                noop_with_empty_axes: false,
            }
        } else {
            Op::ReduceMax {
                keepdims,
                noop_with_empty_axes: false,
            }
        };
        self.emit(
            info,
            o,
            op,
            vec![Some(x), Some(axes)],
            FusedActivation::None,
        )
    }

    /// SOFTMAX along the last axis (TFLite's channels), its beta a Mul in front where it is not 1.
    fn softmax(&mut self, info: &OpInfo, o: &Operator<'m>, index: usize) -> Result<()> {
        let x_t = self.input(info, o, 0)?;
        let rank = self.shape(x_t)?.len();
        let mut x = self.runtime(x_t, index, "input")?;
        let beta = self.opt(info, o.softmax_beta())?;
        if beta != 1.0 {
            let b = self
                .g
                .add_constant("softmax_beta", Tensor::f32(vec![], vec![beta]));
            let scaled = self
                .g
                .fresh_name(&format!("{}/beta", self.names[x_t as usize]));
            let scaled = self.value(scaled);
            self.node(
                "softmax_beta",
                Op::Binary(Binary::Mul),
                vec![Some(x), Some(b)],
                vec![scaled],
            );
            x = scaled;
        }
        let axis = self.axis(info, -1, rank)? as i64;
        let op = Op::Softmax {
            axis,
            coerce_2d: false,
        };
        self.emit(info, o, op, vec![Some(x)], FusedActivation::None)
    }

    /// DEQUANTIZE: of a constant (float16 or int8 weights), folded at import; of a runtime tensor,
    /// an identity.
    fn dequantize_op(&mut self, info: &OpInfo, o: &Operator<'m>, index: usize) -> Result<()> {
        let x_t = self.input(info, o, 0)?;
        match self.constant(x_t)? {
            // float16 or int8 weights: fold now, so filters stay constants
            Some(c) => {
                let out_t = *o
                    .outputs
                    .first()
                    .ok_or_else(|| self.bad(info, "it has no output"))?;
                self.folded.insert(out_t as usize, c);
                Ok(())
            }
            None => {
                let x = self.runtime(x_t, index, "input")?;
                self.emit(info, o, Op::Identity, vec![Some(x)], FusedActivation::None)
            }
        }
    }

    /// An option read, its error as the operator's.
    fn opt<T>(&self, info: &OpInfo, r: std::result::Result<T, String>) -> Result<T> {
        r.map_err(|m| self.bad(info, m))
    }

    /// A rank-`rank` axis of the model (may be negative) as the IR axis.
    fn axis(&self, op: &OpInfo, axis: i64, rank: usize) -> Result<usize> {
        let a = if axis < 0 { axis + rank as i64 } else { axis };
        if a < 0 || a >= rank as i64 {
            return Err(self.bad(op, format!("axis {axis} is out of range for rank {rank}")));
        }
        Ok(if rank == 4 {
            NHWC_AXIS[a as usize]
        } else {
            a as usize
        })
    }

    /// STRIDED_SLICE as a Slice over every axis (rank-4 axes mapped NHWC -> NCHW): constant
    /// begin, end and strides, the begin and end masks; the ellipsis, new-axis and shrink-axis
    /// masks and `offset` are refused.
    fn strided_slice(&mut self, info: &OpInfo, o: &Operator) -> Result<()> {
        let x_t = self.input(info, o, 0)?;
        let rank = self.shape(x_t)?.len();
        let opts = self.opt(info, o.strided_slice())?;
        if opts.other_masks != [0; 3] || opts.offset {
            return Err(self.unsupported(
                info,
                "an ellipsis, new-axis or shrink-axis mask, or offset (nfc takes begin and end masks only)",
            ));
        }
        let mut vectors = Vec::new();
        for (k, what) in [(1, "begin"), (2, "end"), (3, "strides")] {
            let v = self
                .required_constant(info, self.input(info, o, k)?, what)?
                .to_i64_vec();
            if v.len() != rank {
                return Err(self.bad(
                    info,
                    format!("{what} has {} values for a rank-{rank} input", v.len()),
                ));
            }
            vectors.push(v);
        }
        let (begin, end, strides) = (&vectors[0], &vectors[1], &vectors[2]);
        let (mut starts, mut ends, mut axes) = (Vec::new(), Vec::new(), Vec::new());
        for k in 0..rank {
            let (forward, bit) = (strides[k] > 0, 1i64 << k.min(31));
            if strides[k] == 0 {
                return Err(self.bad(info, format!("stride {k} is 0")));
            }
            starts.push(match (opts.begin_mask as i64 & bit != 0, forward) {
                (true, true) => 0,
                (true, false) => i64::MAX,
                (false, _) => begin[k],
            });
            ends.push(match (opts.end_mask as i64 & bit != 0, forward) {
                (true, true) => i64::MAX,
                (true, false) => i64::MIN,
                (false, _) => end[k],
            });
            axes.push(self.axis(info, k as i64, rank)? as i64);
        }
        let x = self.runtime(x_t, info.index, "input")?;
        let mut inputs = vec![Some(x)];
        for (name, v) in [
            ("starts", starts),
            ("ends", ends),
            ("axes", axes),
            ("steps", strides.clone()),
        ] {
            let c = Tensor::i64(vec![v.len()], v);
            inputs.push(Some(self.g.add_constant(&format!("slice_{name}"), c)));
        }
        self.emit(info, o, Op::Slice, inputs, FusedActivation::None)
    }

    /// SPLIT (inputs: axis, tensor; equal parts) and SPLIT_V (tensor, sizes with at most one
    /// -1, axis) as one `SplitPart` node per output, as ONNX's Split imports, the axis mapped
    /// NHWC -> NCHW; the sizes and the axis must be constants.
    fn split(&mut self, info: &OpInfo, o: &Operator) -> Result<()> {
        let by_sizes = info.name == "SPLIT_V";
        let (x_k, axis_k) = if by_sizes { (0, 2) } else { (1, 0) };
        let x_t = self.input(info, o, x_k)?;
        let xs = self.shape(x_t)?;
        let axis = self
            .required_constant(info, self.input(info, o, axis_k)?, "axis")?
            .to_i64_vec();
        let [axis] = axis[..] else {
            return Err(self.bad(info, format!("its axis has {} values, not one", axis.len())));
        };
        let ir_axis = self.axis(info, axis, xs.len())?;
        let dim = xs[axis.rem_euclid(xs.len() as i64) as usize];
        let parts = o.outputs.len();
        let ty = if by_sizes {
            options_type::SPLIT_V
        } else {
            options_type::SPLIT
        };
        match self.opt(info, o.num_splits(ty))? {
            Some(k) if k as i64 != parts as i64 => {
                return Err(self.bad(
                    info,
                    format!("num_splits is {k} but it has {parts} outputs"),
                ));
            }
            _ if parts == 0 => return Err(self.bad(info, "it has no output")),
            _ => {}
        }
        let sizes = if by_sizes {
            let v = self
                .required_constant(info, self.input(info, o, 1)?, "size_splits")?
                .to_i64_vec();
            Some(split_sizes(&v, dim, parts).map_err(|m| self.bad(info, m))?)
        } else if dim % parts != 0 {
            return Err(self.bad(
                info,
                format!("{dim} elements along the axis do not split into {parts} equal parts"),
            ));
        } else {
            None
        };
        let x = self.runtime(x_t, info.index, "input")?;
        for (index, &out_t) in o.outputs.iter().enumerate() {
            let out = self.output(info, out_t)?;
            let name = self.g.value(out).name.clone();
            let op = Op::SplitPart {
                axis: ir_axis as i64,
                index,
                parts,
                sizes: sizes.clone(),
            };
            self.node(&name, op, vec![Some(x)], vec![out]);
        }
        Ok(())
    }

    /// An elementwise operand broadcast against a rank-`rank` result: numpy aligns shapes at the
    /// last axis, which for NHWC is the channel, so a lower-rank operand of a rank-4 result is
    /// first given leading 1s (constants are re-laid out; a runtime one is reshaped when that
    /// keeps its element order).
    fn operand(&mut self, op: &OpInfo, t: i32, rank: usize) -> Result<ValueId> {
        let shape = self.shape(t)?;
        if shape.len() == rank || rank != 4 {
            return self.runtime(t, op.index, "operand");
        }
        let mut full = vec![1; rank - shape.len()];
        full.extend(&shape);
        if let Some(c) = self.constant(t)? {
            let c = ir_constant(&c.reshaped(full));
            return Ok(self.g.add_constant(&self.names[t as usize], c));
        }
        if !layout_free(&full) {
            return Err(self.unsupported(
                op,
                format!("operand '{}' of shape {shape:?} broadcasts over a rank-4 tensor in an order NCHW cannot keep", self.names[t as usize]),
            ));
        }
        let x = self.runtime(t, op.index, "operand")?;
        let target = ir_shape(&full);
        Ok(self.reshape_value(x, &target, &self.names[t as usize].clone()))
    }

    /// A Reshape of `x` to `shape` (IR order) as a new value.
    fn reshape_value(&mut self, x: ValueId, shape: &[usize], hint: &str) -> ValueId {
        let s = self.g.add_constant(
            &format!("{hint}/shape"),
            Tensor::i64(vec![shape.len()], shape.iter().map(|&d| d as i64).collect()),
        );
        let name = self.g.fresh_name(&format!("{hint}/reshaped"));
        let out = self.value(name.clone());
        self.node(
            &name,
            Op::Reshape { allowzero: false },
            vec![Some(x), Some(s)],
            vec![out],
        );
        out
    }

    fn conv(
        &mut self,
        info: &OpInfo,
        o: &Operator,
        opts: &WindowOptions,
        depthwise: bool,
    ) -> Result<()> {
        let x_t = self.input(info, o, 0)?;
        let w = self.required_constant(info, self.input(info, o, 1)?, "filter")?;
        let in_shape = self.shape(x_t)?;
        let (&[_, kh, kw, wc], &[_, _, _, c]) = (w.shape.as_slice(), in_shape.as_slice()) else {
            return Err(self.bad(info, "the filter and the input must be rank 4 (NHWC)"));
        };
        let (weights, group) = if depthwise {
            // [1, kH, kW, C * M] -> [C * M, 1, kH, kW]; output channel c * M + m in both
            let m = wc / c.max(1);
            if c == 0 || wc != c * m || (opts.depth_multiplier != 0 && opts.depth_multiplier != m) {
                return Err(self.bad(info, format!("a depthwise filter of {wc} channels does not fit {c} input channels with depth_multiplier {}", opts.depth_multiplier)));
            }
            let out = vec![wc, 1, kh, kw];
            (crate::interp::transpose(&w, &[3, 0, 1, 2], &out), c)
        } else {
            // OHWI -> OIHW; a filter with fewer input channels than the input is grouped
            if wc == 0 || c % wc != 0 {
                return Err(self.bad(
                    info,
                    format!("a filter of {wc} input channels does not divide the input's {c}"),
                ));
            }
            let o_ch = w.shape[0];
            let out = vec![o_ch, wc, kh, kw];
            (crate::interp::transpose(&w, &[0, 3, 1, 2], &out), c / wc)
        };
        let x = self.runtime(x_t, info.index, "input")?;
        let w = self
            .g
            .add_constant(&self.names[o.inputs[1] as usize], weights);
        let b = self.bias(info, o, 2)?;
        let op = Op::Conv {
            window: window(opts, [kh, kw]),
            group,
            activation: None,
        };
        self.emit(info, o, op, vec![Some(x), Some(w), b], opts.activation)
    }

    /// The optional bias input `k` as an IR constant.
    fn bias(&mut self, info: &OpInfo, o: &Operator, k: usize) -> Result<Option<ValueId>> {
        match o.inputs.get(k) {
            Some(&t) if t >= 0 => {
                let b = self.required_constant(info, t, "bias")?;
                Ok(Some(self.g.add_constant(&self.names[t as usize], b)))
            }
            _ => Ok(None),
        }
    }

    fn transpose_conv(&mut self, info: &OpInfo, o: &Operator, opts: &WindowOptions) -> Result<()> {
        // inputs: output_shape, weights [O, kH, kW, I], input, [bias]
        let x_t = self.input(info, o, 2)?;
        let w = self.required_constant(info, self.input(info, o, 1)?, "filter")?;
        let out_t = *o
            .outputs
            .first()
            .ok_or_else(|| self.bad(info, "it has no output"))?;
        let in_shape = self.shape(x_t)?;
        let out_shape = self.shape(out_t)?;
        let (&[o_ch, kh, kw, i_ch], &[_, ih, iw, c], &[_, oh, ow, _]) = (
            w.shape.as_slice(),
            in_shape.as_slice(),
            out_shape.as_slice(),
        ) else {
            return Err(self.bad(info, "filter, input and output must be rank 4"));
        };
        if i_ch != c {
            return Err(self.unsupported(info, format!("a filter of {i_ch} input channels on an input of {c} (grouped transposed convolutions)")));
        }
        // TFLite pads as the forward convolution from the output size to the input size would
        let mut pads = [0; 4];
        let mut output_padding = [0; 2];
        for (axis, (i, out, k)) in [(ih, oh, kh), (iw, ow, kw)].into_iter().enumerate() {
            let s = opts.stride[axis];
            let begin = match opts.padding {
                Padding::Valid => 0,
                Padding::Same => {
                    let fwd = out.div_ceil(s);
                    ((fwd.saturating_sub(1)) * s + k).saturating_sub(out) / 2
                }
            };
            let full = (i.max(1) - 1) * s + k;
            let Some(rest) = full.checked_sub(begin) else {
                return Err(self.bad(info, "the padding exceeds the output"));
            };
            if rest >= out {
                pads[axis] = begin;
                pads[axis + 2] = rest - out;
            } else {
                pads[axis] = begin;
                output_padding[axis] = out - rest;
            }
        }
        // [O, kH, kW, I] -> ONNX's [I, O, kH, kW]
        let weights = crate::interp::transpose(&w, &[3, 0, 1, 2], &[i_ch, o_ch, kh, kw]);
        let x = self.runtime(x_t, info.index, "input")?;
        let w = self
            .g
            .add_constant(&self.names[o.inputs[1] as usize], weights);
        let b = self.bias(info, o, 3)?;
        let mut window = window(opts, [kh, kw]);
        window.auto_pad = AutoPad::NotSet;
        window.pads = pads;
        let op = Op::ConvTranspose {
            window,
            group: 1,
            output_padding,
            output_shape: None,
            activation: None,
        };
        self.emit(info, o, op, vec![Some(x), Some(w), b], opts.activation)
    }

    fn fully_connected(&mut self, info: &OpInfo, o: &Operator) -> Result<()> {
        let act = o
            .fused_activation(options_type::FULLY_CONNECTED)
            .map_err(|m| self.bad(info, m))?;
        if o.fc_keep_num_dims().map_err(|m| self.bad(info, m))? {
            return Err(self.unsupported(info, "keep_num_dims"));
        }
        let x_t = self.input(info, o, 0)?;
        let w = self.required_constant(info, self.input(info, o, 1)?, "weights")?;
        let in_shape = self.shape(x_t)?;
        let &[out_ch, k] = w.shape.as_slice() else {
            return Err(self.bad(info, "the weights are not [outputs, inputs]"));
        };
        let mut x = self.runtime(x_t, info.index, "input")?;
        let mut weights = w;
        match *in_shape.as_slice() {
            [_, kk] if kk == k => {}
            [n, h, wd, c] if n == 1 && h * wd * c == k => {
                // TFLite flattens NHWC; the IR flattens NCHW: permute the weights' columns
                if !layout_free(&in_shape) {
                    let cols = weights.to_f32_vec();
                    let mut perm = vec![0f32; cols.len()];
                    for oc in 0..out_ch {
                        for y in 0..h {
                            for xx in 0..wd {
                                for ch in 0..c {
                                    let nhwc = (y * wd + xx) * c + ch;
                                    let nchw = (ch * h + y) * wd + xx;
                                    perm[oc * k + nchw] = cols[oc * k + nhwc];
                                }
                            }
                        }
                    }
                    weights = Tensor::f32(vec![out_ch, k], perm);
                }
                let name = self
                    .g
                    .fresh_name(&format!("{}/flat", self.names[x_t as usize]));
                let flat = self.value(name.clone());
                self.node(&name, Op::Flatten { axis: 1 }, vec![Some(x)], vec![flat]);
                x = flat;
            }
            _ => {
                return Err(self.unsupported(
                    info,
                    format!("an input of shape {in_shape:?} with weights of {k} inputs (nfc takes [N, {k}] or one [1, H, W, C] image)"),
                ));
            }
        }
        let w = self
            .g
            .add_constant(&self.names[o.inputs[1] as usize], weights);
        let b = self.bias(info, o, 2)?;
        let op = Op::Gemm {
            alpha: 1.0,
            beta: 1.0,
            trans_a: false,
            trans_b: true,
        };
        self.emit(info, o, op, vec![Some(x), Some(w), b], act)
    }

    fn reshape(&mut self, info: &OpInfo, o: &Operator) -> Result<()> {
        let x_t = self.input(info, o, 0)?;
        let out_t = *o
            .outputs
            .first()
            .ok_or_else(|| self.bad(info, "it has no output"))?;
        let (from, to) = (self.shape(x_t)?, self.shape(out_t)?);
        let mut x = self.runtime(x_t, info.index, "input")?;
        let name = self.names[out_t as usize].clone();
        if layout_free(&from) && layout_free(&to) {
            let target = ir_shape(&to);
            let shape = self.g.add_constant(
                &format!("{name}/shape"),
                Tensor::i64(
                    vec![target.len()],
                    target.iter().map(|&d| d as i64).collect(),
                ),
            );
            let op = Op::Reshape { allowzero: false };
            return self.emit(
                info,
                o,
                op,
                vec![Some(x), Some(shape)],
                FusedActivation::None,
            );
        }
        // the element order differs between the layouts: reshape in NHWC between transposes
        if from.len() == 4 {
            let t = self.g.fresh_name(&format!("{name}/nhwc"));
            let t = self.value(t);
            self.node(
                &format!("{name}/to_nhwc"),
                Op::Transpose {
                    perm: vec![0, 2, 3, 1],
                },
                vec![Some(x)],
                vec![t],
            );
            x = t;
        }
        if to.len() == 4 {
            let r = self.reshape_value(x, &to, &name);
            self.emit(
                info,
                o,
                Op::Transpose {
                    perm: vec![0, 3, 1, 2],
                },
                vec![Some(r)],
                FusedActivation::None,
            )
        } else {
            let shape = self.g.add_constant(
                &format!("{name}/shape"),
                Tensor::i64(vec![to.len()], to.iter().map(|&d| d as i64).collect()),
            );
            self.emit(
                info,
                o,
                Op::Reshape { allowzero: false },
                vec![Some(x), Some(shape)],
                FusedActivation::None,
            )
        }
    }

    fn pad(&mut self, info: &OpInfo, o: &Operator) -> Result<()> {
        let x_t = self.input(info, o, 0)?;
        let rank = self.shape(x_t)?.len();
        let p = self
            .required_constant(info, self.input(info, o, 1)?, "paddings")?
            .to_i64_vec();
        if p.len() != 2 * rank || p.iter().any(|&v| v < 0) {
            return Err(self.bad(
                info,
                format!("paddings {p:?} are not [{rank}, 2] non-negative values"),
            ));
        }
        let mut pads = vec![0i64; 2 * rank];
        for a in 0..rank {
            let ir = if rank == 4 { NHWC_AXIS[a] } else { a };
            pads[ir] = p[2 * a];
            pads[rank + ir] = p[2 * a + 1];
        }
        let x = self.runtime(x_t, info.index, "input")?;
        let pads = self
            .g
            .add_constant("paddings", Tensor::i64(vec![2 * rank], pads));
        let value = match o.inputs.get(2) {
            Some(&t) if t >= 0 => {
                let v = self.required_constant(info, t, "constant value")?;
                Some(self.g.add_constant(
                    "pad_value",
                    Tensor::f32(vec![], vec![v.to_f32_vec().first().copied().unwrap_or(0.0)]),
                ))
            }
            _ => None,
        };
        let op = Op::Pad {
            mode: PadMode::Constant,
        };
        self.emit(
            info,
            o,
            op,
            vec![Some(x), Some(pads), value],
            FusedActivation::None,
        )
    }

    fn resize(&mut self, info: &OpInfo, o: &Operator) -> Result<()> {
        let bilinear = info.name == "RESIZE_BILINEAR";
        let ty = if bilinear {
            options_type::RESIZE_BILINEAR
        } else {
            options_type::RESIZE_NEAREST_NEIGHBOR
        };
        let (align, half) = o.resize_options(ty).map_err(|m| self.bad(info, m))?;
        let x_t = self.input(info, o, 0)?;
        let size = self
            .required_constant(info, self.input(info, o, 1)?, "size")?
            .to_i64_vec();
        let &[n, _, _, c] = self.shape(x_t)?.as_slice() else {
            return Err(self.bad(info, "the input is not rank 4 (NHWC)"));
        };
        let &[h, w] = size.as_slice() else {
            return Err(self.bad(info, format!("size {size:?} is not [height, width]")));
        };
        if align && half {
            return Err(self.bad(info, "align_corners and half_pixel_centers are both set"));
        }
        // TFLite's rules as ONNX coordinate modes (nearest: floor of the mapped coordinate,
        // rounded half up with align_corners or half pixel centres)
        let (coord, nearest) = match (align, half) {
            (true, _) => (CoordMode::AlignCorners, NearestMode::RoundPreferCeil),
            (_, true) if bilinear => (CoordMode::HalfPixel, NearestMode::RoundPreferFloor),
            (_, true) => (CoordMode::HalfPixel, NearestMode::RoundPreferCeil),
            _ if bilinear => (CoordMode::Asymmetric, NearestMode::RoundPreferFloor),
            _ => (CoordMode::Asymmetric, NearestMode::Floor),
        };
        let x = self.runtime(x_t, info.index, "input")?;
        let sizes = self.g.add_constant(
            "resize_sizes",
            Tensor::i64(vec![4], vec![n as i64, c as i64, h, w]),
        );
        let op = Op::Resize {
            mode: if bilinear {
                ResizeMode::Linear
            } else {
                ResizeMode::Nearest
            },
            coord,
            nearest,
        };
        self.emit(
            info,
            o,
            op,
            vec![Some(x), None, None, Some(sizes)],
            FusedActivation::None,
        )
    }
}

/// The IR window of a TFLite convolution or pool (SAME is ONNX's SAME_UPPER).
/// SPLIT_V's `size_splits` for `parts` outputs of an axis of `dim` elements: sizes of at least 0,
/// at most one -1 (the rest of the axis), summing to `dim`.
fn split_sizes(v: &[i64], dim: usize, parts: usize) -> std::result::Result<Vec<usize>, String> {
    let bad = || format!("size_splits {v:?} is not {parts} sizes (one may be -1) summing to {dim}");
    if v.len() != parts
        || v.iter().any(|&s| s < -1 || s > dim as i64)
        || v.iter().filter(|&&s| s == -1).count() > 1
    {
        return Err(bad());
    }
    let known: i64 = v.iter().filter(|&&s| s >= 0).sum();
    let rest = dim as i64 - known;
    if rest < 0 || (!v.contains(&-1) && rest != 0) {
        return Err(bad());
    }
    Ok(v.iter()
        .map(|&s| if s == -1 { rest } else { s } as usize)
        .collect())
}

fn window(o: &WindowOptions, kernel: [usize; 2]) -> Window {
    Window {
        kernel,
        strides: o.stride,
        dilations: o.dilation,
        pads: [0; 4],
        auto_pad: match o.padding {
            Padding::Same => AutoPad::SameUpper,
            Padding::Valid => AutoPad::Valid,
        },
        ceil_mode: false,
    }
}

#[cfg(test)]
mod tests {
    use super::split_sizes;

    #[test]
    fn split_sizes_fill_one_unknown_and_refuse_the_rest() {
        assert_eq!(split_sizes(&[1, -1, 2], 6, 3), Ok(vec![1, 3, 2]));
        assert_eq!(split_sizes(&[2, 4], 6, 2), Ok(vec![2, 4]));
        assert_eq!(split_sizes(&[0, -1], 6, 2), Ok(vec![0, 6]));
        for bad in [
            &[-1, -1, 2][..],
            &[2, 2],
            &[4, 4],
            &[1, -2, 7],
            &[i64::MAX, i64::MAX],
        ] {
            assert!(split_sizes(bad, 6, bad.len()).is_err(), "{bad:?}");
        }
        assert!(
            split_sizes(&[3, 3], 6, 3).is_err(),
            "fewer sizes than outputs"
        );
    }
}
