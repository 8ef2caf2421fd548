#!/usr/bin/env python3
"""Reference fixtures for the Rust face tracker (crates/face): runs the
MediaPipe-style face pipeline with ONNX Runtime on the models in assets/face/
and writes test images and the expected results to tests/data/face/.

Written (all deterministic; reruns give byte-identical files):

    astronaut.png          skimage.data.astronaut() (NASA, public domain, 512x512)
                           averaged over 2x2 blocks to 256x256
    astronaut_turned.png   that 256x256 image turned 25 degrees counter-clockwise
                           (as seen) about its centre, black outside
    two_faces.png          512x256, black: the photo's 256x256 face region at full
                           resolution (rows 0..256, columns 97..353) on the left half,
                           a 179x179 area-averaged copy of it (0.7x) centred in the
                           right half
    black.png              64x48, all black
    reference.json         per image: detections; for the largest one the landmark
                           ROI, 468 landmarks and presence, then the tracking ROI
                           made from those landmarks, its landmarks and presence
    README.md              provenance and the rules below

The PNGs are 8-bit RGB, written by a small PNG encoder of this script (zlib level
9, fixed filter choice, no ancillary chunks) so the bytes do not depend on an
imaging library; they are decoded again with Pillow and the pipeline runs on the
decoded pixels.

Pipeline (the Rust side implements the same rules; all in float64 here, the
model inputs are float32):

  ROI: centre (cx, cy) and side s in image pixels, rotation r in radians. Crop
  axes in the image: ax = (cos r, -sin r), ay = (sin r, cos r) (a positive r turns
  the crop counter-clockwise as seen, image y down). Crop point p (0..1 across the
  crop) <-> image point centre + (ax (p.x - 0.5) + ay (p.y - 0.5)) s.

  Crop N x N: pixel (u, v) samples image point q = to_image(((u+.5)/N, (v+.5)/N)).
  q.x < 0, q.y < 0, q.x > W or q.y > H: black. Else bilinear, texel centres at
  k + 0.5, the four texels clamped to the image. Value v in 0..255 becomes
  v / 255 (hi - lo) + lo; NHWC RGB float32.

  Detector: letterbox ROI (centre (W/2, H/2), side max(W, H), r = 0), 128x128,
  [-1, 1]; 896 anchors, box/keypoint decoding, sigmoid(clip(logit, +-100)) >= 0.5,
  weighted NMS (IoU > 0.3), mapped to the image through the letterbox ROI.

  Rotation from two points (x0, y0) -> (x1, y1) in image pixels:
      r = normalize(atan2(-(y1 - y0), x1 - x0)),  normalize(a) = a - 2 pi floor((a + pi) / (2 pi))
  i.e. r = -(MediaPipe's NormalizedRect.rotation), because the crop axes above turn
  the other way from MediaPipe's (MediaPipe: x axis (cos r, sin r), clockwise as
  seen). With this sign the crop of a tilted face is upright; the script checks
  that (landmarks 33 and 263 level in the crop, |angle| < 10 degrees).

  Landmark ROI from a detection: r from keypoint 0 (subject's right eye) to
  keypoint 1 (left eye); centre = box centre; s = 1.5 max(box w, box h).
  Landmarks: 192x192 crop, [0, 1]; conv2d_21 as 468 x (x, y, z) crop pixels ->
  image: (x, y) / 192 through to_image, z / 192 * s; presence = sigmoid(conv2d_31).

  Tracking ROI from landmarks: r from landmark 33 to landmark 263; every
  landmark's (x, y) projected on the axes (ax, ay) of that r; the axis-aligned
  bounding box in that rotated frame gives the centre (mapped back to the image)
  and s = 1.5 max(bbox w, bbox h). (MediaPipe's FaceLandmarkLandmarksToRoi takes
  the bounding box in image axes instead; reference.json also carries that ROI as
  `tracking_roi_image_bbox`, for comparison only.)

Run from the repository root with the venv of convert_face_models.py:

    /tmp/facevenv/bin/python scripts/face_reference.py            # writes tests/data/face/
    /tmp/facevenv/bin/python scripts/face_reference.py --check    # writes nothing, compares

Options: --models DIR (default assets/face), --out DIR (default tests/data/face),
--check (fail if the files in --out differ from what would be written).
"""

import argparse
import json
import math
import os
import struct
import sys
import zlib

sys.dont_write_bytecode = True  # importing the helper script leaves no __pycache__

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from convert_face_models import ssd_anchors, write_atomic  # noqa: E402

DET_SIZE = 128
LM_SIZE = 192
EYE_SIZE = 64
EYE_ROI_SCALE = 2.3
NUM_LANDMARKS = 468
MIN_SCORE = 0.5
NMS_IOU = 0.3
ROI_SCALE = 1.5
TURN_DEGREES = 25.0
SMALL_SCALE = 0.7
FACE_TILE_ORIGIN = (0, 97)  # (y, x) of the 256x256 face region in the 512x512 photo
UPRIGHT_TOLERANCE_DEG = 10.0

# ---------------------------------------------------------------------------
# Geometry
# ---------------------------------------------------------------------------


def normalize_radians(a):
    return a - 2 * math.pi * math.floor((a + math.pi) / (2 * math.pi))


def rotation_from(p0, p1):
    """The ROI rotation that makes the line p0 -> p1 (image pixels) the crop's +x."""
    return normalize_radians(math.atan2(-(p1[1] - p0[1]), p1[0] - p0[0]))


class Roi:
    def __init__(self, cx, cy, side, rotation):
        self.cx, self.cy, self.side, self.rotation = float(cx), float(cy), float(side), float(rotation)

    def axes(self):
        c, s = math.cos(self.rotation), math.sin(self.rotation)
        return np.array([c, -s]), np.array([s, c])

    def to_image(self, p):
        """p: [..., 2] crop coordinates (0..1) -> [..., 2] image pixels."""
        ax, ay = self.axes()
        p = np.asarray(p, np.float64)
        d = (p[..., 0:1] - 0.5) * ax + (p[..., 1:2] - 0.5) * ay
        return np.array([self.cx, self.cy]) + d * self.side

    def to_json(self):
        return {"centre": [self.cx, self.cy], "side": self.side, "rotation": self.rotation}


def letterbox(w, h):
    return Roi(w / 2, h / 2, max(w, h), 0.0)


def crop(img, roi, n, lo, hi):
    """The crop sampling rule: img uint8 [H, W, 3] -> float32 [1, n, n, 3]."""
    ih, iw = img.shape[:2]
    t = (np.arange(n) + 0.5) / n
    uu, vv = np.meshgrid(t, t)  # uu along columns (u), vv along rows (v)
    q = roi.to_image(np.stack([uu, vv], -1))
    qx, qy = q[..., 0], q[..., 1]
    outside = (qx < 0) | (qy < 0) | (qx > iw) | (qy > ih)
    px, py = qx - 0.5, qy - 0.5
    x0, y0 = np.floor(px), np.floor(py)
    fx, fy = (px - x0)[..., None], (py - y0)[..., None]
    x0, y0 = x0.astype(np.int64), y0.astype(np.int64)
    src = img.astype(np.float64)

    def tex(yy, xx):
        return src[np.clip(yy, 0, ih - 1), np.clip(xx, 0, iw - 1)]

    val = (tex(y0, x0) * (1 - fx) * (1 - fy) + tex(y0, x0 + 1) * fx * (1 - fy)
           + tex(y0 + 1, x0) * (1 - fx) * fy + tex(y0 + 1, x0 + 1) * fx * fy)
    val[outside] = 0.0
    return (val / 255.0 * (hi - lo) + lo).astype(np.float32)[None]


def sigmoid(x):
    return 1.0 / (1.0 + math.exp(-x))


# ---------------------------------------------------------------------------
# Detector
# ---------------------------------------------------------------------------


def decode(regressors, classificators):
    """-> [(score, centre[2], size[2], keypoints[6, 2])] in crop units (0..1), after NMS."""
    anchors = ssd_anchors().astype(np.float64)
    r = regressors.reshape(896, 16).astype(np.float64)
    logit = np.clip(classificators.reshape(896).astype(np.float64), -100, 100)
    score = 1 / (1 + np.exp(-logit))
    centre = anchors + r[:, 0:2] / DET_SIZE
    size = r[:, 2:4] / DET_SIZE
    kps = anchors[:, None, :] + r[:, 4:16].reshape(896, 6, 2) / DET_SIZE
    lo, hi = centre - size / 2, centre + size / 2
    area = size[:, 0] * size[:, 1]
    order = [int(i) for i in np.argsort(-score, kind="stable") if score[i] >= MIN_SCORE]
    out = []
    while order:
        best = order[0]
        group, rest = [], []
        for i in order:
            iw = min(hi[best, 0], hi[i, 0]) - max(lo[best, 0], lo[i, 0])
            ih = min(hi[best, 1], hi[i, 1]) - max(lo[best, 1], lo[i, 1])
            inter = max(iw, 0.0) * max(ih, 0.0)
            union = area[best] + area[i] - inter
            iou = inter / union if union > 0 else 0.0
            (group if iou > NMS_IOU else rest).append(i)
        if len(group) == 1:
            c, s, k = centre[best], size[best], kps[best]
        else:
            w = score[group]
            c = (centre[group] * w[:, None]).sum(0) / w.sum()
            s = (size[group] * w[:, None]).sum(0) / w.sum()
            k = (kps[group] * w[:, None, None]).sum(0) / w.sum()
        out.append((float(score[best]), c, s, k))
        order = rest
    return out


def detect(det_sess, img):
    ih, iw = img.shape[:2]
    roi = letterbox(iw, ih)
    x = crop(img, roi, DET_SIZE, -1.0, 1.0)
    reg, cls = det_sess.run(["regressors", "classificators"], {"input": x})
    dets = []
    for score, c, s, k in decode(reg, cls):
        dets.append({
            "centre": roi.to_image(c), "size": s * roi.side,
            "keypoints": roi.to_image(k), "score": score,
        })
    return roi, dets


# ---------------------------------------------------------------------------
# Landmarks
# ---------------------------------------------------------------------------


def detection_roi(det):
    k = det["keypoints"]
    return Roi(det["centre"][0], det["centre"][1], max(det["size"]) * ROI_SCALE,
               rotation_from(k[0], k[1]))


def landmarks(lm_sess, img, roi):
    x = crop(img, roi, LM_SIZE, 0.0, 1.0)
    mesh, flag = lm_sess.run(["conv2d_21", "conv2d_31"], {"input_1": x})
    raw = mesh.reshape(NUM_LANDMARKS, 3).astype(np.float64)
    xy = roi.to_image(raw[:, :2] / LM_SIZE)
    z = raw[:, 2] / LM_SIZE * roi.side
    logit = float(flag.reshape(()))
    return raw, np.concatenate([xy, z[:, None]], 1), logit


# The eye model crops each eye between these corners (the first at the crop's
# left); it knows the subject's right eye, so the left eye's crop is mirrored.
# RING: the face mesh's landmarks of the eye's opening, in the model's order.
EYES = [
    ("right_eye", 33, 133, False,
     [33, 7, 163, 144, 145, 153, 154, 155, 133, 246, 161, 160, 159, 158, 157, 173]),
    ("left_eye", 362, 263, True,
     [263, 249, 390, 373, 374, 380, 381, 382, 362, 466, 388, 387, 386, 385, 384, 398]),
]


def eye_roi(lm, start, end):
    """MediaPipe's IrisLandmarkLandmarksToRoi in this script's ROI convention."""
    (x0, y0), (x1, y1) = lm[start, :2], lm[end, :2]
    side = EYE_ROI_SCALE * max(abs(x1 - x0), abs(y1 - y0))
    return Roi((x0 + x1) / 2, (y0 + y1) / 2, side, rotation_from(lm[start], lm[end]))


def eye_opening(eye_sess, img, roi, mirrored):
    """The eye model's 16 opening points, image pixels."""
    x = crop(img, roi, EYE_SIZE, 0.0, 1.0)
    if mirrored:
        x = np.ascontiguousarray(x[:, :, ::-1])
    (contour,) = eye_sess.run(["output_eyes_contours_and_brows"], {"input_1": x})
    c = contour.reshape(71, 3)[:16].astype(np.float64)
    u = c[:, 0] / EYE_SIZE
    if mirrored:
        u = 1.0 - u
    return roi.to_image(np.stack([u, c[:, 1] / EYE_SIZE], 1))


def tracking_roi(lm):
    """Rotation 33 -> 263; bounding box in the rotated frame."""
    r = rotation_from(lm[33], lm[263])
    probe = Roi(0, 0, 1, r)
    ax, ay = probe.axes()
    u, v = lm[:, :2] @ ax, lm[:, :2] @ ay
    uc, vc = (u.min() + u.max()) / 2, (v.min() + v.max()) / 2
    c = ax * uc + ay * vc
    return Roi(c[0], c[1], max(u.max() - u.min(), v.max() - v.min()) * ROI_SCALE, r)


def tracking_roi_image_bbox(lm):
    """MediaPipe's own FaceLandmarkLandmarksToRoi: bounding box in image axes."""
    r = rotation_from(lm[33], lm[263])
    lo, hi = lm[:, :2].min(0), lm[:, :2].max(0)
    c = (lo + hi) / 2
    return Roi(c[0], c[1], (hi - lo).max() * ROI_SCALE, r)


def crop_tilt_degrees(raw):
    """Angle of the line landmark 33 -> 263 in crop pixels (0 = level)."""
    d = raw[263, :2] - raw[33, :2]
    return math.degrees(math.atan2(d[1], d[0]))


# ---------------------------------------------------------------------------
# Images
# ---------------------------------------------------------------------------


def area_matrix(n_in, n_out):
    """[n_out, n_in] weights of exact area averaging (box filter) from n_in to n_out."""
    m = np.zeros((n_out, n_in))
    scale = n_in / n_out
    for i in range(n_out):
        a, b = i * scale, (i + 1) * scale
        for j in range(int(math.floor(a)), min(int(math.ceil(b)), n_in)):
            m[i, j] = min(b, j + 1) - max(a, j)
        m[i] /= scale
    return m


def to_u8(a):
    return np.clip(np.floor(a + 0.5), 0, 255).astype(np.uint8)


def resize_area(img, w, h):
    my = area_matrix(img.shape[0], h)
    mx = area_matrix(img.shape[1], w)
    return to_u8(np.einsum("yi,ijc,xj->yxc", my, img.astype(np.float64), mx))


def make_images():
    import skimage.data

    big = skimage.data.astronaut()
    assert big.shape == (512, 512, 3) and big.dtype == np.uint8
    # 2x2 block mean, rounded half up (integer arithmetic)
    blocks = big.astype(np.int64).reshape(256, 2, 256, 2, 3).sum((1, 3))
    astro = ((blocks + 2) // 4).astype(np.uint8)

    # turned by 25 degrees counter-clockwise as seen: output pixel (u, v) samples
    # the source at centre + R * (offset) with the crop rule of a ROI of side 256
    # turned the opposite way (r = -25 degrees in this script's convention)
    turn = Roi(128, 128, 256, -math.radians(TURN_DEGREES))
    turned = to_u8(crop(astro, turn, 256, 0.0, 255.0)[0].astype(np.float64))

    # The whole 256x256 photo on a 512-wide letterbox leaves the face too small
    # for the short-range detector (no detection at all), so two_faces.png uses the
    # face region of the full-resolution photo instead
    y, x = FACE_TILE_ORIGIN
    tile = big[y:y + 256, x:x + 256]
    n = int(round(256 * SMALL_SCALE))
    small = resize_area(tile, n, n)
    two = np.zeros((256, 512, 3), np.uint8)
    two[:, :256] = tile
    ox, oy = 256 + (256 - n) // 2, (256 - n) // 2
    two[oy:oy + n, ox:ox + n] = small

    black = np.zeros((48, 64, 3), np.uint8)
    return [("astronaut.png", astro), ("astronaut_turned.png", turned),
            ("two_faces.png", two), ("black.png", black)], (n, ox, oy)


def png_bytes(img):
    """8-bit RGB PNG: IHDR, one IDAT (zlib level 9), IEND. Filter per row: the
    one of None/Sub/Up/Average/Paeth with the smallest sum of |signed bytes|."""
    h, w, _ = img.shape
    a = img.astype(np.int64)
    raw = bytearray()
    prev = np.zeros((w * 3,), np.int64)
    for y in range(h):
        row = a[y].reshape(-1)
        left = np.concatenate([np.zeros(3, np.int64), row[:-3]])
        upleft = np.concatenate([np.zeros(3, np.int64), prev[:-3]])
        p = left + prev - upleft
        pa, pb, pc = np.abs(p - left), np.abs(p - prev), np.abs(p - upleft)
        paeth = np.where((pa <= pb) & (pa <= pc), left, np.where(pb <= pc, prev, upleft))
        cands = [row, row - left, row - prev, row - (left + prev) // 2, row - paeth]
        cands = [c % 256 for c in cands]
        costs = [int(np.minimum(c, 256 - c).sum()) for c in cands]
        f = int(np.argmin(costs))
        raw.append(f)
        raw += cands[f].astype(np.uint8).tobytes()
        prev = row

    def chunk(tag, data):
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data))

    ihdr = struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr)
            + chunk(b"IDAT", zlib.compress(bytes(raw), 9)) + chunk(b"IEND", b""))


def decode_png(data):
    import io

    from PIL import Image

    im = Image.open(io.BytesIO(data))
    assert im.mode == "RGB", im.mode
    return np.asarray(im, np.uint8).copy()


# ---------------------------------------------------------------------------
# Output
# ---------------------------------------------------------------------------


def g6(x):
    return float(f"{float(x):.6g}")


def rounded(v):
    if isinstance(v, dict):
        return {k: rounded(x) for k, x in v.items()}
    if isinstance(v, np.ndarray):
        return rounded(v.tolist())
    if isinstance(v, (list, tuple)):
        return [rounded(x) for x in v]
    if isinstance(v, (float, np.floating)):
        return g6(v)
    return v


def dumps(v, indent=0):
    """JSON with lists of numbers on one line and lists of such lists one per line."""
    pad, pad1 = " " * indent, " " * (indent + 2)
    if isinstance(v, dict):
        if not v:
            return "{}"
        items = [f"{pad1}{json.dumps(k)}: {dumps(x, indent + 2)}" for k, x in v.items()]
        return "{\n" + ",\n".join(items) + "\n" + pad + "}"
    if isinstance(v, list):
        if not v:
            return "[]"
        if all(not isinstance(x, (dict, list)) for x in v):
            return "[" + ", ".join(json.dumps(x) for x in v) + "]"
        if all(isinstance(x, list) and all(not isinstance(y, (dict, list)) for y in x) for x in v):
            return "[\n" + ",\n".join(pad1 + dumps(x) for x in v) + "\n" + pad + "]"
        return "[\n" + ",\n".join(pad1 + dumps(x, indent + 2) for x in v) + "\n" + pad + "]"
    return json.dumps(v)


def readme(versions, skimage_version, small):
    n, ox, oy = small
    fy, fx = FACE_TILE_ORIGIN
    return f"""# Face tracker test fixtures

Made by `scripts/face_reference.py` (run from the repository root):

    /tmp/facevenv/bin/python scripts/face_reference.py

(the virtual environment of `scripts/convert_face_models.py`, see
`assets/face/README.md`); `--check` writes nothing and fails if these files differ
from what it would write. Reruns give byte-identical files. Made with
{versions}.

## Images (8-bit RGB PNG)

The photo is `skimage.data.astronaut()` from scikit-image {skimage_version}: NASA's
portrait of astronaut Eileen Collins (public domain, a work of the US government;
512x512).

| file | size | how |
|---|---|---|
| `astronaut.png` | 256x256 | the photo averaged over 2x2 blocks (`(sum + 2) // 4`) |
| `astronaut_turned.png` | 256x256 | `astronaut.png` turned {TURN_DEGREES:g} degrees counter-clockwise (as seen) about its centre, black outside: the crop rule below with centre (128, 128), side 256, rotation -{TURN_DEGREES:g} degrees, values rounded half up |
| `two_faces.png` | 512x256 | black; at x 0..256 the photo's face region at full resolution (`astronaut()[{fy}:{fy + 256}, {fx}:{fx + 256}]`), and a {n}x{n} copy of that tile ({SMALL_SCALE:g}x, exact area averaging, rounded half up) at x {ox}..{ox + n}, y {oy}..{oy + n}. (The whole downscaled photo in a 512-wide image makes the face too small for the short-range detector: no detection at all; a 0.6x copy of this tile is not found either, 0.7x scores 0.82.) |
| `black.png` | 64x48 | all black |

The PNGs are written by the script's own encoder (zlib level 9, no ancillary
chunks) and read back with Pillow; the pipeline runs on the decoded pixels.

## `reference.json`

For each image: `width`, `height`, `detector_roi` (the letterbox),
`detections` (each: `centre` [x, y], `size` [w, h], `keypoints` 6 x [x, y], all
image pixels, and `score`), and `face` (null without detections): for the
detection with the largest box area (`detection_index`), `roi`, `landmarks`
(468 x [x, y, z], image pixels), `presence_logit`, `presence`, `crop_tilt_degrees`
(angle of landmark 33 -> 263 in the crop, 0 = upright), then the same for the
tracking ROI made from those landmarks (`tracking_roi`, `tracking_landmarks`,
`tracking_presence_logit`, `tracking_presence`, `tracking_crop_tilt_degrees`).
`tracking_eyes` holds, for `right_eye` and `left_eye`, the eye model's crop made
from the tracking landmarks (`roi`), the face mesh's landmarks of the eye's
opening in the model's order (`ring`) and the model's 16 points of the opening
(`opening`, 16 x [x, y], image pixels).
`tracking_roi_image_bbox` is MediaPipe's own variant of the tracking ROI (bounding
box in image axes), for comparison only; nothing is run on it. A ROI is `centre`
[x, y] and `side` in image pixels and `rotation` in radians. Floats have 6
significant digits; the models ran in ONNX Runtime (CPU), everything else in
float64.

## Rules

- **ROI** (centre c, side s, rotation r): crop axes in the image
  `ax = (cos r, -sin r)`, `ay = (sin r, cos r)` (positive r turns the crop
  counter-clockwise as seen, image y down); crop point p in 0..1 maps to
  `c + (ax (p.x - 0.5) + ay (p.y - 0.5)) s`.
- **Crop** N x N: pixel (u, v) samples `q = to_image(((u + 0.5) / N, (v + 0.5) / N))`;
  black when `q.x < 0 || q.y < 0 || q.x > W || q.y > H`; else bilinear with texel
  centres at k + 0.5 (`p = q - 0.5`, `x0 = floor(p.x)`, `fx = p.x - x0`, likewise y,
  the four texels clamped to the image); value `v / 255 (hi - lo) + lo`; NHWC RGB
  float32.
- **Detector**: letterbox ROI (centre (W/2, H/2), side max(W, H), r = 0), 128x128,
  [lo, hi] = [-1, 1]. Anchors: stride 8, 16x16 cells x 2, then stride 16, 8x8 cells
  x 6, row-major, centre ((col + 0.5) / cells, (row + 0.5) / cells). Box centre =
  anchor + (r0, r1) / 128, size = (r2, r3) / 128, keypoint k = anchor + (r[4+2k],
  r[5+2k]) / 128; score = sigmoid(clip(logit, -100, 100)) >= 0.5; sorted by score
  (descending, stable); weighted NMS: the best and every remaining detection with
  IoU > 0.3 with it (itself included) become their score-weighted mean of centres,
  sizes and keypoints with the best's score. Points map through the letterbox
  ROI's `to_image`, sizes times its side.
- **Rotation** from image point (x0, y0) to (x1, y1):
  `r = normalize(atan2(-(y1 - y0), x1 - x0))`, `normalize(a) = a - 2 pi floor((a + pi) / (2 pi))`.
  This is minus MediaPipe's `NormalizedRect.rotation`
  (`normalize(0 - atan2(-(y1 - y0), x1 - x0))`), because MediaPipe's crop turns the
  other way (its x axis is `(cos r, sin r)`, clockwise as seen). With the axes above
  and this r a tilted face comes out upright (checked: `crop_tilt_degrees` is within
  {UPRIGHT_TOLERANCE_DEG:g} degrees of 0 for every face here, `astronaut_turned.png` included).
- **Landmark ROI** from a detection: r from keypoint 0 (subject's right eye) to
  keypoint 1 (left eye); centre = box centre; side = 1.5 max(box w, box h).
- **Landmarks**: 192x192 crop, [lo, hi] = [0, 1]; `conv2d_21` as 468 x (x, y, z) in
  crop pixels; (x / 192, y / 192) through `to_image`, z / 192 * side;
  presence = sigmoid(`conv2d_31`).
- **Tracking ROI** from landmarks: r from landmark 33 to landmark 263; each
  landmark's (x, y) as coordinates on that r's axes (u = p . ax, v = p . ay); the
  bounding box there: centre `ax (umin + umax) / 2 + ay (vmin + vmax) / 2`,
  side = 1.5 max(umax - umin, vmax - vmin). (MediaPipe's FaceLandmarkLandmarksToRoi
  instead takes the box in image axes: `tracking_roi_image_bbox`.)
- **Eyes** (MediaPipe's IrisLandmarkLandmarksToRoi and IrisLandmarkCpu): for the
  subject's right eye the corners 33 -> 133, for the left 362 -> 263; ROI centre
  their midpoint, r from the first to the second, side = 2.3 max(|dx|, |dy|);
  64x64 crop, [lo, hi] = [0, 1], the left eye's crop mirrored left to right
  (the model knows the right eye); `output_eyes_contours_and_brows` as 71 x
  (x, y, z) crop pixels, of which the first 16 are the opening (0 and 8 the
  corners, 1..8 the lower lid, 9..16 the upper); (x / 64, y / 64), x mirrored
  back as 1 - x for the left eye, through `to_image`.
"""


def main():
    repo = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--models", default=os.path.join(repo, "assets", "face"),
                    help="folder with the ONNX models (default: assets/face)")
    ap.add_argument("--out", default=os.path.join(repo, "tests", "data", "face"),
                    help="output folder (default: tests/data/face)")
    ap.add_argument("--check", action="store_true",
                    help="write nothing; fail if the files in --out differ")
    args = ap.parse_args()

    import onnxruntime as ort
    import PIL
    import skimage

    versions = (f"scikit-image {skimage.__version__}, numpy {np.__version__}, "
                f"onnxruntime {ort.__version__}, Pillow {PIL.__version__}, "
                f"Python {sys.version.split()[0]}")

    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    opts.inter_op_num_threads = 1

    def session(name):
        return ort.InferenceSession(os.path.join(args.models, name), opts,
                                    providers=["CPUExecutionProvider"])

    det_sess = session("face_detection_short_range.onnx")
    lm_sess = session("face_landmark.onnx")
    eye_sess = session("iris_landmark.onnx")

    images, small = make_images()
    files = {}
    result = {
        "generator": "scripts/face_reference.py",
        "models": ["assets/face/face_detection_short_range.onnx", "assets/face/face_landmark.onnx",
                   "assets/face/iris_landmark.onnx"],
        "units": "image pixels (x right, y down); rotation radians, see README.md",
        "images": {},
    }
    failed = []
    for name, arr in images:
        data = png_bytes(arr)
        img = decode_png(data)
        assert np.array_equal(img, arr), name
        files[name] = data
        ih, iw = img.shape[:2]
        det_roi, dets = detect(det_sess, img)
        entry = {"width": iw, "height": ih, "detector_roi": det_roi.to_json(),
                 "detections": [dict(d) for d in dets], "face": None}
        print(f"{name} ({iw}x{ih}): {len(dets)} detection(s)")
        for d in dets:
            print(f"  score {d['score']:.4f} centre ({d['centre'][0]:.1f}, {d['centre'][1]:.1f}) "
                  f"size {d['size'][0]:.1f}x{d['size'][1]:.1f}")
        if dets:
            best = max(range(len(dets)), key=lambda i: (dets[i]["size"][0] * dets[i]["size"][1], -i))
            roi = detection_roi(dets[best])
            raw, lm, logit = landmarks(lm_sess, img, roi)
            troi = tracking_roi(lm)
            traw, tlm, tlogit = landmarks(lm_sess, img, troi)
            face = {
                "detection_index": best,
                "roi": roi.to_json(),
                "landmarks": lm, "presence_logit": logit, "presence": sigmoid(logit),
                "crop_tilt_degrees": crop_tilt_degrees(raw),
                "tracking_roi": troi.to_json(),
                "tracking_landmarks": tlm, "tracking_presence_logit": tlogit,
                "tracking_presence": sigmoid(tlogit),
                "tracking_crop_tilt_degrees": crop_tilt_degrees(traw),
                "tracking_roi_image_bbox": tracking_roi_image_bbox(lm).to_json(),
                "tracking_eyes": {},
            }
            for eye, start, end, mirrored, ring in EYES:
                eroi = eye_roi(tlm, start, end)
                face["tracking_eyes"][eye] = {
                    "roi": eroi.to_json(), "ring": ring,
                    "opening": eye_opening(eye_sess, img, eroi, mirrored),
                }
            entry["face"] = face
            for label, r, lg, tilt in [("landmark ROI", roi, logit, face["crop_tilt_degrees"]),
                                       ("tracking ROI", troi, tlogit, face["tracking_crop_tilt_degrees"])]:
                print(f"  {label}: centre ({r.cx:.2f}, {r.cy:.2f}) side {r.side:.2f} rotation "
                      f"{math.degrees(r.rotation):.2f} deg; presence {sigmoid(lg):.4f} "
                      f"(logit {lg:.2f}); 33->263 in crop {tilt:.2f} deg")
                if abs(tilt) > UPRIGHT_TOLERANCE_DEG:
                    failed.append(f"{name} {label}: crop not upright ({tilt:.1f} deg)")
                if sigmoid(lg) <= 0.5:
                    failed.append(f"{name} {label}: presence {sigmoid(lg):.3f} <= 0.5")
        result["images"][name] = entry

    # the turn of astronaut_turned.png must show up as +TURN_DEGREES in the ROI
    # rotation (landmark-based, so the detector's keypoint noise stays out)
    faces = {k: v["face"] for k, v in result["images"].items()}
    if faces["astronaut.png"] and faces["astronaut_turned.png"]:
        turn = math.degrees(faces["astronaut_turned.png"]["tracking_roi"]["rotation"]
                            - faces["astronaut.png"]["tracking_roi"]["rotation"])
        print(f"tracking ROI rotation, turned - upright: {turn:.2f} deg (image turned {TURN_DEGREES:g})")
        if abs(turn - TURN_DEGREES) > 2.0:
            failed.append(f"turned - upright ROI rotation {turn:.2f} deg, expected {TURN_DEGREES:g}")
    else:
        failed.append("no face in astronaut.png or astronaut_turned.png")
    if not faces["two_faces.png"] or len(result["images"]["two_faces.png"]["detections"]) != 2:
        failed.append("two_faces.png: expected 2 detections")
    if result["images"]["black.png"]["detections"]:
        failed.append("black.png: expected no detection")

    files["reference.json"] = (dumps(rounded(result)) + "\n").encode()
    files["README.md"] = readme(versions, skimage.__version__, small).encode()

    if failed:
        for f in failed:
            print("FAILED " + f)
        sys.exit(1)
    total = sum(len(d) for d in files.values())
    stale = []
    for fname, data in sorted(files.items()):
        path = os.path.join(args.out, fname)
        if args.check:
            if not (os.path.exists(path) and open(path, "rb").read() == data):
                stale.append(fname)
            continue
        os.makedirs(args.out, exist_ok=True)
        write_atomic(path, data)
        print(f"wrote {path} ({len(data)} bytes)")
    print(f"total {total} bytes")
    if stale:
        sys.exit("differs from what would be written: " + ", ".join(stale))


if __name__ == "__main__":
    main()
