#!/usr/bin/env python3
"""Convert Google's MediaPipe face models (Apache-2.0) from TFLite to ONNX and
verify the conversion (files in assets/face/, described in assets/face/README.md).

Source: the PyPI wheel of mediapipe 0.10.14 (a zip); only files inside it are
read, mediapipe itself is never imported:

    mediapipe/modules/face_detection/face_detection_short_range.tflite
        BlazeFace short range, input 1x128x128x3   -> face_detection_short_range.onnx
    mediapipe/modules/face_landmark/face_landmark.tflite
        468-point face mesh, input 1x192x192x3      -> face_landmark.onnx
    mediapipe/modules/iris_landmark/iris_landmark.tflite
        eye contours (71 points) and iris (5) of one eye, input 1x64x64x3
                                                    -> iris_landmark.onnx
    mediapipe/modules/face_landmark/face_landmark_with_attention.tflite
        478 points with irises; tried, but it uses MediaPipe's custom TFLite ops
        (Landmarks2TransformMatrix, TransformTensorBilinear, TransformLandmarks)
        that neither this converter nor a plain TFLite interpreter has, so it is
        reported as not converted and skipped
    mediapipe-0.10.14.dist-info/LICENSE             -> LICENSE (Apache-2.0 text)

Conversion: a small converter of its own (the `tflite` flatbuffer schema package
plus `onnx.helper`; tflite2onnx 0.4.1 cannot do these models: it crashes on the
landmark model's PRELU layout and only warns its way through the float16
weights). The float16 weights behind DEQUANTIZE ops are folded to float32
constants. The ONNX graph keeps the TFLite interface exactly: the same input
and output names, NHWC float32 input, outputs in the TFLite shapes; inside it
runs NCHW (one Transpose after the input, Transposes back before Reshapes and
outputs). Opset 13, IR version 8 (loads in onnxruntime 1.31). Output is
deterministic: the same wheel gives byte-identical files.

Verification: for each model, the TFLite interpreter (ai_edge_litert, both with
its default XNNPACK delegate and with the plain builtin kernels) and ONNX
Runtime run the same inputs, and every output tensor must agree:
max|onnx - tflite| / max|tflite| <= --rtol (default 1e-4) per output. Inputs:
scikit-image's astronaut photo (NASA, public domain; upright, mirrored and
rotated by 25 degrees) and random tensors. The detector input is the photo
resized to 128x128 in [-1, 1]; the landmark input is the MediaPipe crop around
the face found by the detector (rotated by the eye line, 1.5x, 192x192, [0, 1]),
so the check also exercises the anchor decoding and ROI maths that
assets/face/README.md describes (asserted: one face with score > 0.5, the
subject's right eye left of its left eye, face flag > 0.5). The iris model's
inputs are the two eye crops MediaPipe's IrisLandmarkLandmarksToRoi makes from
those landmarks (centred between the eye's corners, turned along them, 2.3x
the corners' longer axis-aligned extent, 64x64, [0, 1], the subject's left eye
mirrored; asserted: each eye's contour lies inside its crop with its corners
at the two ends). Exit status 1 if a
required model fails to convert or verify.

Setup (a virtual environment outside the repository):

    python3 -m venv /tmp/facevenv
    /tmp/facevenv/bin/pip install tflite==2.18.0 onnx==1.23.2 ai-edge-litert==2.4.1 \
        onnxruntime==1.31.1 numpy scikit-image

Run (from the repository root):

    /tmp/facevenv/bin/python scripts/convert_face_models.py \
        --wheel mediapipe-0.10.14-cp311-cp311-manylinux_2_17_x86_64.manylinux2014_x86_64.whl

Without --wheel the wheel is looked for in ., /tmp/wheels and the script's
folder, and otherwise fetched with `pip download --no-deps mediapipe==0.10.14`
(pinned to the cp311 manylinux_2_17_x86_64 wheel) into a temporary folder.
Files are written to --out (default assets/face/ of the repository) through a
temporary file and a rename. --check writes nothing and fails if the files in
--out differ from what would be written. --dump-graphs FILE writes, as text,
the MediaPipe graph configs (anchor, decoding and ROI options) that are
compiled into the wheel's _framework_bindings .so, found by scanning it.
"""

import argparse
import glob
import hashlib
import io
import math
import os
import subprocess
import sys
import tempfile
import zipfile

import numpy as np

MEDIAPIPE_VERSION = "0.10.14"
WHEEL_GLOB = f"mediapipe-{MEDIAPIPE_VERSION}-*.whl"
WHEEL_NAME = (
    f"mediapipe-{MEDIAPIPE_VERSION}-cp311-cp311-manylinux_2_17_x86_64.manylinux2014_x86_64.whl"
)
WHEEL_SHA256 = "a807328339e7356fda0bb14df12fedbf1d33bdf81649c5f8666b0026b1cc30b4"
LICENSE_MEMBER = f"mediapipe-{MEDIAPIPE_VERSION}.dist-info/LICENSE"
BINDINGS_GLOB = "mediapipe/python/_framework_bindings"

# name, member in the wheel, sha256 of the .tflite, required
MODELS = [
    (
        "face_detection_short_range",
        "mediapipe/modules/face_detection/face_detection_short_range.tflite",
        "bbff11cebd1eb27a1e004cae0b0e63ec8c551cbf34a4451148b4908b8db3eca8",
        True,
    ),
    (
        "face_landmark",
        "mediapipe/modules/face_landmark/face_landmark.tflite",
        "1055cb9d4a9ca8b8c688902a3a5194311138ba256bcc94e336d8373a5f30c814",
        True,
    ),
    (
        "iris_landmark",
        "mediapipe/modules/iris_landmark/iris_landmark.tflite",
        "d1744d2a09c25f501d39eba4faff47e53ecca8852c5ce19bce8eeac39357521f",
        True,
    ),
    (
        "face_landmark_with_attention",
        "mediapipe/modules/face_landmark/face_landmark_with_attention.tflite",
        "e06a804e0144f9929eda782122916b35d60c697c3c9344013ca2bbe76a6ce2b4",
        False,
    ),
]

OPSET = 13
IR_VERSION = 8

# ---------------------------------------------------------------------------
# Getting the wheel
# ---------------------------------------------------------------------------


def sha256(data):
    return hashlib.sha256(data).hexdigest()


def find_wheel(arg, tmp):
    if arg:
        return arg
    here = os.path.dirname(os.path.abspath(__file__))
    for d in [".", "/tmp/wheels", here]:
        hits = sorted(glob.glob(os.path.join(d, WHEEL_GLOB)))
        if hits:
            return hits[0]
    print(f"mediapipe wheel not found; pip download --no-deps mediapipe=={MEDIAPIPE_VERSION}")
    cmd = [
        sys.executable, "-m", "pip", "download", "--no-deps", "--only-binary=:all:",
        "--platform", "manylinux_2_17_x86_64", "--python-version", "311",
        f"mediapipe=={MEDIAPIPE_VERSION}", "-d", tmp,
    ]
    subprocess.run(cmd, check=True)
    hits = sorted(glob.glob(os.path.join(tmp, WHEEL_GLOB)))
    if not hits:
        sys.exit("pip download did not produce a mediapipe wheel")
    return hits[0]


# ---------------------------------------------------------------------------
# TFLite -> ONNX
# ---------------------------------------------------------------------------

NHWC, NCHW = "nhwc", "nchw"  # layout of the ONNX value that holds a TFLite tensor
TO_NCHW = [0, 3, 1, 2]
TO_NHWC = [0, 2, 3, 1]


class Unsupported(Exception):
    pass


def _enum_names(cls):
    return {v: k for k, v in vars(cls).items() if not k.startswith("_")}


class Converter:
    """Converts the single subgraph of a float TFLite model to an ONNX ModelProto.

    Handles the ops of MediaPipe's face detector and face mesh: CONV_2D,
    DEPTHWISE_CONV_2D, ADD, MUL, RELU, RELU6, PRELU, PAD, MAX_POOL_2D, RESHAPE,
    CONCATENATION and DEQUANTIZE (of constant float16 weights, folded).
    """

    def __init__(self, buf, name):
        import tflite
        from tflite.BuiltinOperator import BuiltinOperator
        from tflite.TensorType import TensorType

        self.tfl = tflite
        self.opnames = _enum_names(BuiltinOperator)
        self.tnames = _enum_names(TensorType)
        self.buf = buf
        self.name = name
        self.model = tflite.Model.GetRootAsModel(buf, 0)
        if self.model.SubgraphsLength() != 1:
            raise Unsupported(f"{self.model.SubgraphsLength()} subgraphs")
        self.g = self.model.Subgraphs(0)
        self.nodes = []
        self.inits = []
        self.consts = {}  # tensor index -> numpy array (TFLite layout)
        self.vals = {}  # (tensor index, layout) -> ONNX value name
        self.n_init = 0
        self.graph_io = set(self.g.InputsAsNumpy().tolist()) | set(self.g.OutputsAsNumpy().tolist())

    # -- tensors ----------------------------------------------------------
    def tensor(self, i):
        return self.g.Tensors(i)

    def shape(self, i):
        return [int(d) for d in self.tensor(i).ShapeAsNumpy()]

    def tname(self, i):
        return self.tensor(i).Name().decode()

    def onnx_name(self, i, layout):
        if i in self.graph_io and layout == NHWC:
            return self.tname(i)
        return f"t{i}" if layout == NHWC else f"t{i}_nchw"

    def buffer_array(self, i):
        t = self.tensor(i)
        b = self.model.Buffers(t.Buffer())
        if b is None or b.DataLength() == 0:
            if b is not None and b.Offset() > 1:
                raise Unsupported(f"tensor {i}: external buffer data")
            return None
        dtype = {
            "FLOAT32": np.float32, "FLOAT16": np.float16, "INT32": np.int32, "INT64": np.int64,
        }.get(self.tnames[t.Type()])
        if dtype is None:
            raise Unsupported(f"tensor {i} ({self.tname(i)}): type {self.tnames[t.Type()]}")
        return np.frombuffer(b.DataAsNumpy().tobytes(), dtype=dtype).reshape(self.shape(i))

    def const(self, i):
        if i not in self.consts:
            a = self.buffer_array(i)
            if a is None:
                raise Unsupported(f"tensor {i} ({self.tname(i)}) is not a constant")
            self.consts[i] = a
        return self.consts[i]

    def is_const(self, i):
        return i in self.consts or self.buffer_array(i) is not None

    def init(self, array, hint):
        from onnx import numpy_helper

        name = f"c{self.n_init}_{hint}"
        self.n_init += 1
        self.inits.append(numpy_helper.from_array(np.ascontiguousarray(array), name))
        return name

    def node(self, op, inputs, outputs, **attrs):
        from onnx import helper

        self.nodes.append(
            helper.make_node(op, inputs, outputs, name=f"n{len(self.nodes)}_{op}", **attrs)
        )

    def get(self, i, layout):
        """ONNX value name of TFLite tensor i in the given layout (Transpose if needed)."""
        if (i, layout) in self.vals:
            return self.vals[(i, layout)]
        other = NCHW if layout == NHWC else NHWC
        if (i, other) not in self.vals:
            raise Unsupported(f"tensor {i} ({self.tname(i)}) used before it is produced")
        if len(self.shape(i)) != 4:
            raise Unsupported(f"tensor {i}: layout change of a {len(self.shape(i))}-D tensor")
        out = self.onnx_name(i, layout)
        self.node("Transpose", [self.vals[(i, other)]], [out],
                  perm=TO_NCHW if layout == NCHW else TO_NHWC)
        self.vals[(i, layout)] = out
        return out

    def layout_of(self, i):
        return NCHW if (i, NCHW) in self.vals else NHWC

    def put(self, i, layout):
        name = self.onnx_name(i, layout)
        self.vals[(i, layout)] = name
        return name

    def activation(self, i, layout, fused, src):
        """Return the output name for op output i, appending its fused activation."""
        from tflite.ActivationFunctionType import ActivationFunctionType as A

        if fused == A.NONE:
            return src
        out = self.put(i, layout)
        if fused == A.RELU:
            self.node("Relu", [src], [out])
        elif fused == A.RELU6:
            lo = self.init(np.array(0, np.float32), "zero")
            hi = self.init(np.array(6, np.float32), "six")
            self.node("Clip", [src, lo, hi], [out])
        else:
            raise Unsupported(f"fused activation {fused}")
        return out

    def fused_out(self, i, layout, fused):
        """Name for the raw result of an op whose fused activation may follow."""
        if fused == 0:
            return self.put(i, layout)
        return self.onnx_name(i, layout) + "_pre"

    @staticmethod
    def same_pads(in_hw, k_hw, s_hw, d_hw, padding, out_hw):
        pads_begin, pads_end = [], []
        for n, k, s, d, o in zip(in_hw, k_hw, s_hw, d_hw, out_hw):
            ek = (k - 1) * d + 1
            if padding == 0:  # SAME
                want = -(-n // s)
                total = max((want - 1) * s + ek - n, 0)
            else:  # VALID
                want = -(-(n - ek + 1) // s)
                total = 0
            if want != o:
                raise Unsupported(f"output size {o} != expected {want}")
            pads_begin.append(total // 2)
            pads_end.append(total - total // 2)
        return pads_begin + pads_end

    # -- ops --------------------------------------------------------------
    def convert(self):
        from onnx import TensorProto, helper

        tfl = self.tfl
        for i in self.g.InputsAsNumpy().tolist():
            self.put(i, NHWC)
        for k in range(self.g.OperatorsLength()):
            op = self.g.Operators(k)
            oc = self.model.OperatorCodes(op.OpcodeIndex())
            code = max(oc.BuiltinCode(), oc.DeprecatedBuiltinCode())
            opname = self.opnames.get(code, str(code))
            if opname == "CUSTOM":
                opname = "CUSTOM:" + oc.CustomCode().decode()
            ins = op.InputsAsNumpy().tolist()
            outs = op.OutputsAsNumpy().tolist()
            handler = getattr(self, "op_" + opname, None)
            if handler is None:
                raise Unsupported(f"TFLite op {opname} (operator {k}, output {self.tname(outs[0])!r})")
            opts = op.BuiltinOptions()
            handler(op, ins, outs, opts, tfl)

        inputs = [
            helper.make_tensor_value_info(self.tname(i), TensorProto.FLOAT, self.shape(i))
            for i in self.g.InputsAsNumpy().tolist()
        ]
        outputs = []
        for i in self.g.OutputsAsNumpy().tolist():
            name = self.get(i, NHWC)
            if name != self.tname(i):
                self.node("Identity", [name], [self.tname(i)])
            outputs.append(helper.make_tensor_value_info(self.tname(i), TensorProto.FLOAT, self.shape(i)))
        graph = helper.make_graph(self.nodes, self.name, inputs, outputs, self.inits)
        model = helper.make_model(
            graph,
            opset_imports=[helper.make_opsetid("", OPSET)],
            producer_name="travatar scripts/convert_face_models.py",
            producer_version="1",
        )
        model.ir_version = IR_VERSION
        return model

    def opts(self, opts, cls):
        o = cls()
        o.Init(opts.Bytes, opts.Pos)
        return o

    def op_DEQUANTIZE(self, op, ins, outs, opts, tfl):
        if not self.is_const(ins[0]):
            raise Unsupported("DEQUANTIZE of a non-constant tensor")
        a = self.const(ins[0])
        if a.dtype != np.float16:
            raise Unsupported(f"DEQUANTIZE of {a.dtype} (only float16 is folded)")
        self.consts[outs[0]] = a.astype(np.float32)

    def _conv(self, ins, outs, o, depthwise):
        x = self.get(ins[0], NCHW)
        w = self.const(ins[1]).astype(np.float32)
        if depthwise:  # [1, kh, kw, C*m] -> [C*m, 1, kh, kw]
            w = w.transpose(3, 0, 1, 2)
            group = self.shape(ins[0])[3]
        else:  # [O, kh, kw, I] -> [O, I, kh, kw]
            w = w.transpose(0, 3, 1, 2)
            group = 1
        kh, kw = w.shape[2], w.shape[3]
        s = [o.StrideH(), o.StrideW()]
        d = [o.DilationHFactor(), o.DilationWFactor()]
        in_shape, out_shape = self.shape(ins[0]), self.shape(outs[0])
        pads = self.same_pads(in_shape[1:3], [kh, kw], s, d, o.Padding(), out_shape[1:3])
        args = [x, self.init(w, "w")]
        if len(ins) > 2 and ins[2] >= 0:
            args.append(self.init(self.const(ins[2]).astype(np.float32), "b"))
        fused = o.FusedActivationFunction()
        raw = self.fused_out(outs[0], NCHW, fused)
        self.node("Conv", args, [raw], kernel_shape=[kh, kw], strides=s, dilations=d,
                  pads=pads, group=group)
        self.activation(outs[0], NCHW, fused, raw)

    def op_CONV_2D(self, op, ins, outs, opts, tfl):
        self._conv(ins, outs, self.opts(opts, tfl.Conv2DOptions), depthwise=False)

    def op_DEPTHWISE_CONV_2D(self, op, ins, outs, opts, tfl):
        self._conv(ins, outs, self.opts(opts, tfl.DepthwiseConv2DOptions), depthwise=True)

    def _operand(self, i, layout, rank):
        if self.is_const(i):
            a = self.const(i).astype(np.float32)
            if layout == NCHW:
                a = a.reshape((1,) * (rank - a.ndim) + a.shape).transpose(TO_NCHW)
            return self.init(a, "k")
        if layout == NCHW and len(self.shape(i)) != 4:
            raise Unsupported(f"broadcast of {len(self.shape(i))}-D tensor {i} against NCHW")
        return self.get(i, layout)

    def _binary(self, onnx_op, ins, outs, fused):
        rank = len(self.shape(outs[0]))
        layout = NCHW if rank == 4 and any(
            not self.is_const(i) and self.layout_of(i) == NCHW for i in ins) else NHWC
        args = [self._operand(i, layout, rank) for i in ins]
        raw = self.fused_out(outs[0], layout, fused)
        self.node(onnx_op, args, [raw])
        self.activation(outs[0], layout, fused, raw)

    def op_ADD(self, op, ins, outs, opts, tfl):
        fused = self.opts(opts, tfl.AddOptions).FusedActivationFunction() if opts else 0
        self._binary("Add", ins, outs, fused)

    def op_MUL(self, op, ins, outs, opts, tfl):
        fused = self.opts(opts, tfl.MulOptions).FusedActivationFunction() if opts else 0
        self._binary("Mul", ins, outs, fused)

    def op_RELU(self, op, ins, outs, opts, tfl):
        layout = self.layout_of(ins[0])
        self.node("Relu", [self.get(ins[0], layout)], [self.put(outs[0], layout)])

    def op_RELU6(self, op, ins, outs, opts, tfl):
        layout = self.layout_of(ins[0])
        self.activation(outs[0], layout, 3, self.get(ins[0], layout))

    def op_PRELU(self, op, ins, outs, opts, tfl):
        layout = self.layout_of(ins[0])
        x = self.get(ins[0], layout)
        slope = self._operand(ins[1], layout, len(self.shape(ins[0])))
        self.node("PRelu", [x, slope], [self.put(outs[0], layout)])

    def op_PAD(self, op, ins, outs, opts, tfl):
        layout = self.layout_of(ins[0])
        p = self.const(ins[1]).astype(np.int64)  # [rank, 2], TFLite (NHWC) dims
        if layout == NCHW:
            p = p[TO_NCHW]
        pads = self.init(np.concatenate([p[:, 0], p[:, 1]]), "pads")
        self.node("Pad", [self.get(ins[0], layout), pads], [self.put(outs[0], layout)],
                  mode="constant")

    def op_MAX_POOL_2D(self, op, ins, outs, opts, tfl):
        o = self.opts(opts, tfl.Pool2DOptions)
        k = [o.FilterHeight(), o.FilterWidth()]
        s = [o.StrideH(), o.StrideW()]
        pads = self.same_pads(self.shape(ins[0])[1:3], k, s, [1, 1], o.Padding(),
                              self.shape(outs[0])[1:3])
        fused = o.FusedActivationFunction()
        raw = self.fused_out(outs[0], NCHW, fused)
        self.node("MaxPool", [self.get(ins[0], NCHW)], [raw], kernel_shape=k, strides=s,
                  pads=pads)
        self.activation(outs[0], NCHW, fused, raw)

    def op_RESHAPE(self, op, ins, outs, opts, tfl):
        shape = self.init(np.array(self.shape(outs[0]), np.int64), "shape")
        self.node("Reshape", [self.get(ins[0], NHWC), shape], [self.put(outs[0], NHWC)])

    def op_CONCATENATION(self, op, ins, outs, opts, tfl):
        o = self.opts(opts, tfl.ConcatenationOptions)
        rank = len(self.shape(outs[0]))
        axis = o.Axis() % rank
        if any(self.is_const(i) for i in ins):
            raise Unsupported("CONCATENATION with a constant input")
        layout = NCHW if rank == 4 and all(self.layout_of(i) == NCHW for i in ins) else NHWC
        if layout == NCHW:
            axis = TO_NCHW.index(axis)
        fused = o.FusedActivationFunction()
        raw = self.fused_out(outs[0], layout, fused)
        self.node("Concat", [self.get(i, layout) for i in ins], [raw], axis=axis)
        self.activation(outs[0], layout, fused, raw)


def convert(tflite_bytes, name, tflite_sha):
    import onnx

    model = Converter(tflite_bytes, name).convert()
    model.doc_string = (
        f"{name}.tflite from the PyPI wheel mediapipe {MEDIAPIPE_VERSION} (Google, Apache-2.0), "
        f"sha256 {tflite_sha}, converted to ONNX by scripts/convert_face_models.py. "
        "Input NHWC float32; see assets/face/README.md."
    )
    for k, v in [("source", f"mediapipe=={MEDIAPIPE_VERSION}:{name}.tflite"),
                 ("source_sha256", tflite_sha), ("license", "Apache-2.0"),
                 ("input_layout", "NHWC")]:
        p = model.metadata_props.add()
        p.key, p.value = k, v
    onnx.checker.check_model(model, full_check=True)
    return model.SerializeToString(deterministic=True)


# ---------------------------------------------------------------------------
# MediaPipe pre- and post-processing (numpy), used to build real inputs and to
# check that the interface described in assets/face/README.md holds
# ---------------------------------------------------------------------------

DET_SIZE = 128
LM_SIZE = 192
IRIS_SIZE = 64


def ssd_anchors():
    """SsdAnchorsCalculator for face_detection_short_range: [896, 2] (x, y) centres.

    input 128x128, num_layers 4, strides [8, 16, 16, 16], aspect_ratios [1.0],
    interpolated_scale_aspect_ratio 1.0 (one extra anchor per layer),
    anchor_offset 0.5, fixed_anchor_size true (w = h = 1). Layers that share a
    stride share a feature map: 16x16 cells x 2 anchors, then 8x8 cells x 6.
    """
    strides = [8, 16, 16, 16]
    out = []
    layer = 0
    while layer < len(strides):
        per_cell = 0
        last = layer
        while last < len(strides) and strides[last] == strides[layer]:
            per_cell += 2  # aspect ratio 1.0 + the interpolated one
            last += 1
        fm = math.ceil(DET_SIZE / strides[layer])
        for y in range(fm):
            for x in range(fm):
                for _ in range(per_cell):
                    out.append(((x + 0.5) / fm, (y + 0.5) / fm))
        layer = last
    a = np.array(out, np.float32)
    assert a.shape == (896, 2)
    return a


def decode_detections(regressors, classificators, min_score=0.5, nms_iou=0.3):
    """TensorsToDetections + weighted NMS; returns [(score, box[4], kps[6,2])],
    box = (xmin, ymin, w, h), all normalised to the 128x128 input."""
    anchors = ssd_anchors()
    r = regressors.reshape(896, 16).astype(np.float64)
    logit = np.clip(classificators.reshape(896).astype(np.float64), -100, 100)
    score = 1 / (1 + np.exp(-logit))
    cx = r[:, 0] / DET_SIZE + anchors[:, 0]
    cy = r[:, 1] / DET_SIZE + anchors[:, 1]
    w = r[:, 2] / DET_SIZE
    h = r[:, 3] / DET_SIZE
    kps = r[:, 4:16].reshape(896, 6, 2) / DET_SIZE + anchors[:, None, :]
    boxes = np.stack([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2], 1)
    idx = [i for i in np.argsort(-score, kind="stable") if score[i] >= min_score]
    dets = []
    while idx:
        top = boxes[idx[0]]
        ix0 = np.maximum(top[0], boxes[idx, 0])
        iy0 = np.maximum(top[1], boxes[idx, 1])
        ix1 = np.minimum(top[2], boxes[idx, 2])
        iy1 = np.minimum(top[3], boxes[idx, 3])
        inter = np.clip(ix1 - ix0, 0, None) * np.clip(iy1 - iy0, 0, None)
        area = lambda b: (b[..., 2] - b[..., 0]) * (b[..., 3] - b[..., 1])
        iou = inter / (area(top) + area(boxes[idx]) - inter)
        cluster = [i for i, v in zip(idx, iou) if v > nms_iou]
        idx = [i for i, v in zip(idx, iou) if not v > nms_iou]
        wts = score[cluster][:, None]
        b = (boxes[cluster] * wts).sum(0) / wts.sum()
        k = (kps[cluster] * wts[:, :, None]).sum(0) / wts.sum()
        dets.append((float(score[cluster[0]]), np.array([b[0], b[1], b[2] - b[0], b[3] - b[1]]), k))
    return dets


def face_roi(det, img_w, img_h):
    """FaceDetectionFrontDetectionToRoi: (cx, cy, w, h) normalised, rotation in radians."""
    _, (xmin, ymin, w, h), kps = det
    x0, y0 = kps[0, 0] * img_w, kps[0, 1] * img_h  # right eye (subject's)
    x1, y1 = kps[1, 0] * img_w, kps[1, 1] * img_h  # left eye
    rot = 0.0 - math.atan2(-(y1 - y0), x1 - x0)
    rot = rot - 2 * math.pi * math.floor((rot + math.pi) / (2 * math.pi))
    long_side = max(w * img_w, h * img_h)
    return xmin + w / 2, ymin + h / 2, long_side / img_w * 1.5, long_side / img_h * 1.5, rot


def sample_rect(img, cx, cy, w, h, rot, out_w, out_h, border="replicate"):
    """Bilinear crop of a rotated rectangle (pixels; rot clockwise in image
    coordinates, as MediaPipe's ImageToTensorCalculator) -> float [out_h, out_w, 3]."""
    ih, iw = img.shape[:2]
    u = (np.arange(out_w) + 0.5) / out_w - 0.5
    v = (np.arange(out_h) + 0.5) / out_h - 0.5
    uu, vv = np.meshgrid(u * w, v * h)
    c, s = math.cos(rot), math.sin(rot)
    x = cx + c * uu - s * vv - 0.5
    y = cy + s * uu + c * vv - 0.5
    x0 = np.floor(x).astype(int)
    y0 = np.floor(y).astype(int)
    fx = (x - x0)[..., None]
    fy = (y - y0)[..., None]
    src = img.astype(np.float64)

    def px(yy, xx):
        inside = (xx >= 0) & (xx < iw) & (yy >= 0) & (yy < ih)
        v = src[np.clip(yy, 0, ih - 1), np.clip(xx, 0, iw - 1)]
        return v if border == "replicate" else v * inside[..., None]

    top = px(y0, x0) * (1 - fx) + px(y0, x0 + 1) * fx
    bot = px(y0 + 1, x0) * (1 - fx) + px(y0 + 1, x0 + 1) * fx
    return top * (1 - fy) + bot * fy


def detector_input(img):
    """Whole image, letterboxed to a square (zero border), 128x128 RGB in [-1, 1]."""
    ih, iw = img.shape[:2]
    side = max(iw, ih)
    t = sample_rect(img, iw / 2, ih / 2, side, side, 0.0, DET_SIZE, DET_SIZE, border="zero")
    return (t / 255.0 * 2 - 1).astype(np.float32)[None]


def landmark_input(img, roi):
    ih, iw = img.shape[:2]
    cx, cy, w, h, rot = roi
    t = sample_rect(img, cx * iw, cy * ih, w * iw, h * ih, rot, LM_SIZE, LM_SIZE)
    return (t / 255.0).astype(np.float32)[None]


def photos():
    import skimage.data

    a = skimage.data.astronaut()  # 512x512 RGB uint8
    h, w = a.shape[:2]
    rotated = sample_rect(a, w / 2, h / 2, w, h, math.radians(25), w, h).round().astype(np.uint8)
    return [("astronaut", a), ("astronaut_mirrored", a[:, ::-1].copy()),
            ("astronaut_rot25", rotated)]


# ---------------------------------------------------------------------------
# Verification
# ---------------------------------------------------------------------------


class Runners:
    def __init__(self, tflite_bytes, onnx_bytes):
        import onnxruntime as ort
        from ai_edge_litert.interpreter import Interpreter, OpResolverType

        self.tfl = {}
        for label, resolver in [("xnnpack", OpResolverType.AUTO),
                                ("builtin", OpResolverType.BUILTIN_WITHOUT_DEFAULT_DELEGATES)]:
            it = Interpreter(model_content=tflite_bytes, num_threads=1,
                             experimental_op_resolver_type=resolver)
            it.allocate_tensors()
            self.tfl[label] = it
        so = ort.SessionOptions()
        so.intra_op_num_threads = 1
        so.inter_op_num_threads = 1
        self.ort = ort.InferenceSession(onnx_bytes, so, providers=["CPUExecutionProvider"])
        it = self.tfl["xnnpack"]
        self.in_detail = it.get_input_details()[0]
        self.out_names = [d["name"] for d in it.get_output_details()]
        onnx_outs = [o.name for o in self.ort.get_outputs()]
        if sorted(onnx_outs) != sorted(self.out_names):
            raise AssertionError(f"outputs differ: {onnx_outs} vs {self.out_names}")

    def run_tflite(self, x, label="xnnpack"):
        it = self.tfl[label]
        it.set_tensor(self.in_detail["index"], x)
        it.invoke()
        return {d["name"]: it.get_tensor(d["index"]).copy() for d in it.get_output_details()}

    def run_onnx(self, x):
        outs = self.ort.run(None, {self.ort.get_inputs()[0].name: x})
        return {o.name: v for o, v in zip(self.ort.get_outputs(), outs)}


def compare(runners, x, label, rtol, results):
    got = runners.run_onnx(x)
    ok = True
    for ref_label in runners.tfl:
        ref = runners.run_tflite(x, ref_label)
        for name in runners.out_names:
            r, o = ref[name], got[name]
            if r.shape != o.shape:
                raise AssertionError(f"{name}: shape {o.shape} vs {r.shape}")
            diff = float(np.max(np.abs(o.astype(np.float64) - r)))
            scale = float(np.max(np.abs(r)))
            rel = diff / max(scale, 1e-12)
            good = rel <= rtol
            ok &= good
            results.append((label, ref_label, name, diff, scale, rel, good))
    return ok, runners.run_tflite(x, "xnnpack")


def print_results(results):
    print(f"  {'input':24s} {'tflite':8s} {'output':16s} {'max_abs':>10s} {'max|ref|':>10s} "
          f"{'max_rel':>10s}")
    for label, ref_label, name, diff, scale, rel, good in results:
        print(f"  {label:24s} {ref_label:8s} {name:16s} {diff:10.3e} {scale:10.3e} {rel:10.3e}"
              f"{'' if good else '  FAIL'}")


def verify_detector(runners, rtol, n_random):
    results, ok, faces = [], True, {}
    for label, img in photos():
        x = detector_input(img)
        good, ref = compare(runners, x, label, rtol, results)
        ok &= good
        dets = decode_detections(ref["regressors"], ref["classificators"])
        faces[label] = (img, dets)
    rng = np.random.default_rng(0)
    for k in range(n_random):
        x = rng.uniform(-1, 1, (1, DET_SIZE, DET_SIZE, 3)).astype(np.float32)
        good, _ = compare(runners, x, f"random{k}", rtol, results)
        ok &= good
    print_results(results)
    for label, (img, dets) in faces.items():
        desc = ", ".join(f"score {s:.3f} box {np.round(b, 3).tolist()}" for s, b, _ in dets)
        print(f"  {label}: {len(dets)} face(s): {desc}")
        if len(dets) != 1:
            raise AssertionError(f"{label}: expected exactly one face, got {len(dets)}")
        _, _, kps = dets[0]
        if not kps[0, 0] < kps[1, 0]:
            raise AssertionError(f"{label}: keypoint 0 (right eye) is not left of keypoint 1")
    return ok, faces


def verify_landmarks(runners, faces, rtol, n_random):
    results, ok, flags = [], True, []
    if faces is None:
        raise AssertionError("the detector is needed to make the landmark model's face crops")
    for label, (img, dets) in faces.items():
        roi = face_roi(dets[0], img.shape[1], img.shape[0])
        x = landmark_input(img, roi)
        good, ref = compare(runners, x, label + "_crop", rtol, results)
        ok &= good
        lm = ref["conv2d_21"].reshape(468, 3)
        flag = float(ref["conv2d_31"].reshape(()))
        flags.append((label, roi, flag, lm))
    rng = np.random.default_rng(1)
    for k in range(n_random):
        x = rng.uniform(0, 1, (1, LM_SIZE, LM_SIZE, 3)).astype(np.float32)
        good, ref = compare(runners, x, f"random{k}", rtol, results)
        ok &= good
        flags.append((f"random{k}", None, float(ref["conv2d_31"].reshape(())), None))
    print_results(results)
    crops = {}
    for label, roi, flag, lm in flags:
        p = 1 / (1 + math.exp(-flag))
        extra = ""
        if roi is not None:
            extra = (f", roi centre ({roi[0]:.3f}, {roi[1]:.3f}) size {roi[2]:.3f}x{roi[3]:.3f} "
                     f"rotation {math.degrees(roi[4]):.1f} deg, landmarks x [{lm[:, 0].min():.1f}, "
                     f"{lm[:, 0].max():.1f}] y [{lm[:, 1].min():.1f}, {lm[:, 1].max():.1f}]")
            if p <= 0.5:
                raise AssertionError(f"{label}: face flag {p:.3f} <= 0.5 on a face crop")
            if not lm[33, 0] < lm[263, 0]:
                raise AssertionError(f"{label}: landmark 33 (right eye) not left of 263")
        print(f"  {label}: face flag logit {flag:.3f} (sigmoid {p:.3f}){extra}")
        if roi is not None:
            crops[label] = (faces[label][0], landmarks_to_image(lm, roi, faces[label][0]))
    return ok, crops


def landmarks_to_image(lm, roi, img):
    """Landmark model output (crop pixels of `roi`) -> image pixels (x, y)."""
    ih, iw = img.shape[:2]
    cx, cy, w, h, rot = roi
    u = lm[:, 0] / LM_SIZE - 0.5
    v = lm[:, 1] / LM_SIZE - 0.5
    c, s = math.cos(rot), math.sin(rot)
    return np.stack([cx * iw + c * u * w * iw - s * v * h * ih,
                     cy * ih + s * u * w * iw + c * v * h * ih], axis=1)


# The eye corners MediaPipe's iris graph crops each eye between; the model
# knows the subject's right eye (image left), so the left one is mirrored.
IRIS_EYES = [("right_eye", 33, 133, False), ("left_eye", 362, 263, True)]


def iris_roi(pts, start, end):
    """IrisLandmarkLandmarksToRoi: (cx, cy, side, rotation), image pixels."""
    (x0, y0), (x1, y1) = pts[start], pts[end]
    side = 2.3 * max(abs(x1 - x0), abs(y1 - y0))
    return (x0 + x1) / 2, (y0 + y1) / 2, side, math.atan2(y1 - y0, x1 - x0)


def iris_input(img, roi, flip):
    cx, cy, side, rot = roi
    t = sample_rect(img, cx, cy, side, side, rot, IRIS_SIZE, IRIS_SIZE)
    if flip:
        t = t[:, ::-1]
    return (t / 255.0).astype(np.float32)[None]


def verify_iris(runners, crops, rtol, n_random):
    results, ok, shapes = [], True, []
    if not crops:
        raise AssertionError("the landmark model is needed to make the iris model's eye crops")
    for label, (img, pts) in crops.items():
        for eye, start, end, flip in IRIS_EYES:
            x = iris_input(img, iris_roi(pts, start, end), flip)
            good, ref = compare(runners, x, f"{label}_{eye}", rtol, results)
            ok &= good
            shapes.append((f"{label}_{eye}", ref["output_eyes_contours_and_brows"].reshape(71, 3)))
    rng = np.random.default_rng(2)
    for k in range(n_random):
        x = rng.uniform(0, 1, (1, IRIS_SIZE, IRIS_SIZE, 3)).astype(np.float32)
        good, _ = compare(runners, x, f"random{k}", rtol, results)
        ok &= good
    print_results(results)
    for label, c in shapes:
        eye = c[:16]
        print(f"  {label}: contour x [{eye[:, 0].min():.1f}, {eye[:, 0].max():.1f}] "
              f"y [{eye[:, 1].min():.1f}, {eye[:, 1].max():.1f}] of {IRIS_SIZE}")
        if not (eye[:, :2].min() > 0 and eye[:, :2].max() < IRIS_SIZE):
            raise AssertionError(f"{label}: the eye contour leaves its crop")
        if not (eye[0, 0] <= eye[:, 0].min() + 1 and eye[8, 0] >= eye[:, 0].max() - 1):
            raise AssertionError(f"{label}: contour points 0 and 8 are not the eye's corners")
    return ok


# ---------------------------------------------------------------------------
# Graph configs compiled into the wheel (for --dump-graphs)
# ---------------------------------------------------------------------------

GRAPH_TYPES = [
    "FaceDetectionShortRangeCpu", "FaceDetectionShortRange", "FaceDetection",
    "FaceDetectionFrontDetectionToRoi", "FaceLandmarkCpu", "FaceLandmarksModelLoader",
    "TensorsToFaceLandmarks", "FaceLandmarkLandmarksToRoi", "TensorsToFaceLandmarksWithAttention",
]


def dump_graphs(zf, path):
    """Find serialized CalculatorGraphConfigs by their `type` field in the wheel's
    _framework_bindings .so and print them with the wheel's own *_pb2.py."""
    import importlib

    tmp = tempfile.mkdtemp(prefix="mp_pb2_")
    for n in zf.namelist():
        if n.startswith("mediapipe/") and n.endswith("_pb2.py"):
            zf.extract(n, tmp)
    for root, _, _ in os.walk(os.path.join(tmp, "mediapipe")):
        open(os.path.join(root, "__init__.py"), "a").close()  # stub packages, no .so
    sys.path.insert(0, tmp)
    for root, _, files in os.walk(os.path.join(tmp, "mediapipe")):
        for f in sorted(files):
            if f.endswith("_pb2.py"):
                mod = os.path.relpath(os.path.join(root, f[:-3]), tmp).replace(os.sep, ".")
                try:
                    importlib.import_module(mod)
                except Exception:
                    pass
    from google.protobuf import descriptor_pool, text_format
    from mediapipe.framework import calculator_pb2

    so_name = next(n for n in zf.namelist() if n.startswith(BINDINGS_GLOB))
    data = zf.read(so_name)

    def varint(b, i):
        r = s = 0
        while True:
            c = b[i]
            i += 1
            r |= (c & 0x7F) << s
            s += 7
            if not c & 0x80:
                return r, i

    def skim(b, i):  # end of a run of well-formed protobuf fields starting at i
        while i < len(b):
            try:
                key, j = varint(b, i)
                wt = key & 7
                if key >> 3 == 0:
                    return i
                if wt == 0:
                    _, j = varint(b, j)
                elif wt == 1:
                    j += 8
                elif wt == 5:
                    j += 4
                elif wt == 2:
                    n, j = varint(b, j)
                    j += n
                else:
                    return i
            except IndexError:
                return i
            if j > len(b):
                return i
            i = j
        return i

    lines = [f"# CalculatorGraphConfigs found in {so_name} of the mediapipe {MEDIAPIPE_VERSION} wheel"]
    for t in GRAPH_TYPES:
        tb = t.encode()
        p = data.find(b"\xa2\x01" + bytes([len(tb)]) + tb)  # field 20 `type`
        if p < 0:
            lines.append(f"\n# {t}: not found")
            continue
        end = skim(data, p)
        found = None
        for s in range(p - 1, max(0, p - 60000), -1):
            if data[s] != 0x0A or skim(data, s) < end:
                continue
            try:
                g = calculator_pb2.CalculatorGraphConfig.FromString(data[s:end])
            except Exception:
                continue
            if g.type == t and g.node and all(n.calculator for n in g.node):
                found = (s, g)
        if found is None:
            lines.append(f"\n# {t}: could not be parsed")
            continue
        s, g = found
        lines.append(f"\n# ---- {t} (bytes {s}..{end} of the .so)")
        lines.append(text_format.MessageToString(g, descriptor_pool=descriptor_pool.Default()))
    with open(path, "w") as f:
        f.write("\n".join(lines))
    print(f"graph configs written to {path}")


# ---------------------------------------------------------------------------


def write_atomic(path, data):
    d = os.path.dirname(path) or "."
    fd, tmp = tempfile.mkstemp(prefix="." + os.path.basename(path) + ".", suffix=".tmp", dir=d)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def main():
    repo = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--wheel", help=f"the mediapipe {MEDIAPIPE_VERSION} wheel (default: look "
                    "for it, else pip download it)")
    ap.add_argument("--out", default=os.path.join(repo, "assets", "face"),
                    help="output folder (default: assets/face of the repository)")
    ap.add_argument("--rtol", type=float, default=1e-4,
                    help="max |onnx - tflite| / max |tflite| per output (default 1e-4)")
    ap.add_argument("--random", type=int, default=3, help="random inputs per model (default 3)")
    ap.add_argument("--check", action="store_true",
                    help="write nothing; fail if the files in --out differ")
    ap.add_argument("--no-sha-check", action="store_true",
                    help="accept .tflite files whose sha256 differs from the recorded one")
    ap.add_argument("--dump-graphs", metavar="FILE",
                    help="also write the MediaPipe graph configs found in the wheel as text")
    args = ap.parse_args()

    with tempfile.TemporaryDirectory(prefix="mediapipe_wheel_") as tmp:
        wheel = find_wheel(args.wheel, tmp)
        wheel_bytes = open(wheel, "rb").read()
        print(f"wheel {os.path.basename(wheel)} sha256 {sha256(wheel_bytes)}")
        if sha256(wheel_bytes) != WHEEL_SHA256:
            print(f"  note: the recorded wheel ({WHEEL_NAME}) has sha256 {WHEEL_SHA256}")
        zf = zipfile.ZipFile(io.BytesIO(wheel_bytes))

        if args.dump_graphs:
            dump_graphs(zf, args.dump_graphs)

        files = {"LICENSE": zf.read(LICENSE_MEMBER)}
        failed = []
        det_faces = None
        eye_crops = None
        for name, member, want_sha, required in MODELS:
            print(f"\n== {name} ({member})")
            data = zf.read(member)
            got_sha = sha256(data)
            print(f"  tflite {len(data)} bytes, sha256 {got_sha}")
            if got_sha != want_sha and not args.no_sha_check:
                sys.exit(f"{member}: sha256 {got_sha}, expected {want_sha} (--no-sha-check to go on)")
            try:
                onnx_bytes = convert(data, name, got_sha)
            except Unsupported as e:
                msg = f"not converted: {e}"
                try:  # does the TFLite interpreter itself run it?
                    from ai_edge_litert.interpreter import Interpreter

                    it = Interpreter(model_content=data, num_threads=1)
                    it.allocate_tensors()
                except Exception as e2:
                    msg += "; TFLite interpreter: " + " ".join(str(e2).split())
                print("  " + msg)
                if required:
                    failed.append(f"{name}: {msg}")
                continue
            print(f"  onnx {len(onnx_bytes)} bytes, sha256 {sha256(onnx_bytes)}")
            runners = Runners(data, onnx_bytes)
            if name == "face_detection_short_range":
                ok, det_faces = verify_detector(runners, args.rtol, args.random)
            elif name == "face_landmark":
                ok, eye_crops = verify_landmarks(runners, det_faces, args.rtol, args.random)
            elif name == "iris_landmark":
                ok = verify_iris(runners, eye_crops, args.rtol, args.random)
            else:
                ok = all(compare(runners, np.random.default_rng(k).uniform(
                    0, 1, runners.in_detail["shape"]).astype(np.float32), f"random{k}",
                    args.rtol, [])[0] for k in range(args.random))
            if not ok:
                failed.append(f"{name}: outputs differ by more than rtol {args.rtol}")
                continue
            files[name + ".onnx"] = onnx_bytes

    print()
    if failed:
        for f in failed:
            print("FAILED " + f)
        sys.exit(1)
    stale = []
    for fname, data in sorted(files.items()):
        path = os.path.join(args.out, fname)
        if args.check:
            same = os.path.exists(path) and open(path, "rb").read() == data
            print(f"{'same' if same else 'DIFFERS'} {path}")
            if not same:
                stale.append(path)
        else:
            os.makedirs(args.out, exist_ok=True)
            write_atomic(path, data)
            print(f"wrote {path} ({len(data)} bytes, sha256 {sha256(data)})")
    if stale:
        sys.exit(1)


if __name__ == "__main__":
    main()
