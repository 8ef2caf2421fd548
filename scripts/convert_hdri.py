#!/usr/bin/env python3
"""Convert lat-long HDR environments from the npm package `@pmndrs/assets` into
EXR files the Rust `exr` crate can read, plus a stats JSON per map.

The package (CC0, maps from Poly Haven) ships each map as `hdri/<name>.exr.js`: a JS
module whose default export is a `data:application/exr;base64,...` URL holding a
512x256 half-float EXR with DWAB compression. The Rust `exr` crate cannot decode DWAB,
so this script decodes it with the OpenEXR Python bindings and re-writes the very same
pixels (bit for bit, no clamping, no resampling) as a scanline EXR with ZIP compression
and channels R, G, B (no alpha) to `<out>/<name>.exr`. It reads the written file back
and refuses unless every channel sample's bits equal the decoded ones.

It also writes `<out>/<name>.stats.json` (see `stats_for`) so that a Rust test can
check that its loader reads exactly the same data: size, per-channel raw mean, mean
after clamping negatives to 0, negative and non-finite counts, min, max, a hash of the
pixels and a few sample pixels at fixed positions.

Usage (see assets/env/README.md for the full, reproducible recipe):

    (cd /tmp && npm pack @pmndrs/assets@1.7.0)
    python3 -m venv /tmp/venv-hdri && /tmp/venv-hdri/bin/pip install -r scripts/requirements-hdri.txt
    /tmp/venv-hdri/bin/python scripts/convert_hdri.py \
        --package /tmp/pmndrs-assets-1.7.0.tgz --out assets/env studio sunset forest

`--package` takes the tarball that `npm pack` writes, or a folder: the unpacked
`package/` folder (the one holding package.json and hdri/), or a folder above it.
`--list` prints the map names the package has. Exit status: 0 on success, 1 on any
refused input, with a message that names the file at fault.
"""

from __future__ import annotations

import argparse
import base64
import binascii
import hashlib
import json
import os
import re
import sys
import tarfile
import tempfile

import numpy as np

try:
    import OpenEXR
except ImportError:  # pragma: no cover - depends on the environment
    sys.exit(
        "convert_hdri: the Python package `OpenEXR` is missing; install it with\n"
        "  pip install -r scripts/requirements-hdri.txt   (into a virtual environment)"
    )

EXR_MAGIC = b"\x76\x2f\x31\x01"
DATA_URL = re.compile(r"data:application/(?:exr|octet-binary|octet-stream);base64,([A-Za-z0-9+/=\s]+)")
CHANNELS = ("R", "G", "B")

# Fixed sample positions, as fractions of (width - 1, height - 1), so that the same
# list works for any map size. Rounded to the nearest pixel; (x, y) = (column, row),
# row 0 is the top row (straight up).
SAMPLE_FRACTIONS = [
    (0.0, 0.0),
    (1.0, 0.0),
    (0.5, 0.25),
    (0.25, 0.5),
    (0.5, 0.5),
    (0.75, 0.5),
    (0.0, 1.0),
    (0.9, 0.85),
]


class Refusal(Exception):
    """Bad input: the message names the file at fault."""


# --------------------------------------------------------------------------- package


class Package:
    """The npm package, read from a tarball or a folder."""

    def __init__(self, path: str):
        self.path = path
        self.tarball_sha256 = None
        if os.path.isfile(path):
            try:
                self._tar = tarfile.open(path, "r:*")
            except tarfile.TarError as e:
                raise Refusal(f"{path}: not a readable tarball ({e})")
            with open(path, "rb") as f:
                self.tarball_sha256 = hashlib.sha256(f.read()).hexdigest()
            names = self._tar.getnames()
            roots = sorted({n.split("/", 1)[0] for n in names if "/" in n})
            self._prefix = next((r + "/" for r in roots if r + "/package.json" in names), None)
            if self._prefix is None:
                raise Refusal(f"{path}: tarball has no <root>/package.json (not an npm package?)")
            self._files = {n[len(self._prefix):] for n in names if n.startswith(self._prefix)}
            self._root = None
        elif os.path.isdir(path):
            self._tar = None
            for cand in (path, os.path.join(path, "package")):
                if os.path.isfile(os.path.join(cand, "package.json")):
                    self._root = cand
                    break
            else:
                raise Refusal(f"{path}: no package.json here nor in {os.path.join(path, 'package')}")
            self._files = set()
            for dirpath, _dirs, files in os.walk(self._root):
                for fn in files:
                    rel = os.path.relpath(os.path.join(dirpath, fn), self._root)
                    self._files.add(rel.replace(os.sep, "/"))
        else:
            raise Refusal(f"{path}: no such file or folder (give the npm pack tarball or its unpacked folder)")

        meta = json.loads(self.read("package.json").decode("utf-8"))
        self.name = meta.get("name")
        self.version = meta.get("version")
        self.license = meta.get("license")
        if not self.name or not self.version:
            raise Refusal(f"{self.describe('package.json')}: no name or version field")

    def describe(self, rel: str) -> str:
        if self._tar is not None:
            return f"{self.path}:{self._prefix}{rel}"
        return os.path.join(self._root, rel)

    def has(self, rel: str) -> bool:
        return rel in self._files

    def read(self, rel: str) -> bytes:
        if not self.has(rel):
            raise Refusal(f"{self.describe(rel)}: no such file in the package")
        if self._tar is not None:
            f = self._tar.extractfile(self._prefix + rel)
            if f is None:
                raise Refusal(f"{self.describe(rel)}: not a regular file")
            return f.read()
        with open(os.path.join(self._root, rel), "rb") as f:
            return f.read()

    def hdri_names(self) -> list[str]:
        out = []
        for rel in self._files:
            m = re.fullmatch(r"hdri/([^/]+)\.exr\.js", rel)
            if m:
                out.append(m.group(1))
        return sorted(out)


# --------------------------------------------------------------------------- decoding


def exr_bytes_from_module(js: bytes, where: str) -> bytes:
    """The EXR bytes inside a JS module's base64 data URL."""
    text = js.decode("utf-8", errors="replace")
    m = DATA_URL.search(text)
    if not m:
        raise Refusal(f"{where}: no base64 EXR data URL (data:application/exr;base64,...) in this JS module")
    try:
        data = base64.b64decode("".join(m.group(1).split()), validate=True)
    except (binascii.Error, ValueError) as e:
        raise Refusal(f"{where}: the base64 data does not decode ({e})")
    if not data:
        raise Refusal(f"{where}: the base64 EXR data is empty")
    return data


def read_exr(data: bytes, where: str) -> tuple[dict, dict[str, np.ndarray]]:
    """Decode EXR bytes: (header, {channel: HxW array}) with the file's own pixel type."""
    if data[:4] != EXR_MAGIC:
        raise Refusal(f"{where}: the data is not an EXR (magic {data[:4].hex()} instead of {EXR_MAGIC.hex()})")
    # The bindings read from a path, so go through a temporary file.
    with tempfile.TemporaryDirectory() as tmp:
        p = os.path.join(tmp, "in.exr")
        with open(p, "wb") as f:
            f.write(data)
        try:
            with OpenEXR.File(p, separate_channels=True) as exr:
                header = dict(exr.header())
                chans = {name: np.array(ch.pixels, copy=True) for name, ch in exr.channels().items()}
        except Exception as e:  # the bindings raise plain RuntimeError and friends
            raise Refusal(f"{where}: OpenEXR cannot decode this EXR ({e})")
    return header, chans


def check_image(header: dict, chans: dict[str, np.ndarray], where: str) -> tuple[int, int, np.dtype]:
    names = sorted(chans)
    if names != sorted(CHANNELS):
        raise Refusal(f"{where}: channels {names}, expected exactly R, G, B")
    dtypes = {chans[c].dtype for c in CHANNELS}
    if len(dtypes) != 1 or next(iter(dtypes)) not in (np.dtype(np.float16), np.dtype(np.float32)):
        raise Refusal(f"{where}: channel types {sorted(str(d) for d in dtypes)}, expected all half or all float")
    shapes = {chans[c].shape for c in CHANNELS}
    if len(shapes) != 1 or len(next(iter(shapes))) != 2:
        raise Refusal(f"{where}: channels differ in shape or are subsampled ({sorted(shapes)})")
    h, w = next(iter(shapes))
    if w != 2 * h:
        raise Refusal(f"{where}: size {w}x{h} is not a lat-long map (width must be 2 x height)")
    (x0, y0), (x1, y1) = header["dataWindow"]
    if (int(x1) - int(x0) + 1, int(y1) - int(y0) + 1) != (w, h):
        raise Refusal(f"{where}: data window {header['dataWindow']} does not match the pixel arrays {w}x{h}")
    return w, h, next(iter(dtypes))


def write_exr(path: str, chans: dict[str, np.ndarray]) -> None:
    """Scanline, ZIP compression, channels R G B, same pixel type as given."""
    header = {
        "compression": OpenEXR.ZIP_COMPRESSION,
        "type": OpenEXR.scanlineimage,
        "lineOrder": OpenEXR.INCREASING_Y,
    }
    channels = {c: OpenEXR.Channel(c, np.ascontiguousarray(chans[c])) for c in CHANNELS}
    tmp = path + ".tmp"
    with OpenEXR.File(header, channels) as exr:
        exr.write(tmp)
    os.replace(tmp, path)


def bits(a: np.ndarray) -> np.ndarray:
    return a.view(np.uint16 if a.dtype == np.float16 else np.uint32)


# --------------------------------------------------------------------------- stats


def pixel_sha256(chans: dict[str, np.ndarray]) -> str:
    """sha256 over the R, then G, then B planes, each row-major from the top row, each
    sample as its little-endian bits (2 bytes for half, 4 for float)."""
    h = hashlib.sha256()
    for c in CHANNELS:
        b = bits(chans[c])
        h.update(b.astype("<u2" if b.itemsize == 2 else "<u4").tobytes())
    return h.hexdigest()


def stats_for(chans: dict[str, np.ndarray], w: int, h: int) -> dict:
    """Per-channel statistics over the values as float32 would hold them, in float64."""
    per = {}
    for c in CHANNELS:
        v = chans[c].astype(np.float32).astype(np.float64)
        finite = np.isfinite(v)
        fv = v[finite]
        per[c] = {
            "mean": float(fv.mean()) if fv.size else None,
            "mean_clamped": float(np.maximum(fv, 0.0).mean()) if fv.size else None,
            "negative": int((fv < 0).sum()),
            "non_finite": int((~finite).sum()),
            "min": float(fv.min()) if fv.size else None,
            "max": float(fv.max()) if fv.size else None,
        }
    samples = []
    for fx, fy in SAMPLE_FRACTIONS:
        x = int(round(fx * (w - 1)))
        y = int(round(fy * (h - 1)))
        samples.append({
            "x": x,
            "y": y,
            "rgb": [float(np.float32(chans[c][y, x])) for c in CHANNELS],
            "rgb_bits": [f"0x{int(bits(chans[c])[y, x]):0{4 if chans[c].dtype == np.float16 else 8}x}"
                         for c in CHANNELS],
        })
    # Luminance of the top and bottom quarter of rows: a lat-long map of an outdoor
    # scene is brighter at the top (straight up) than at the bottom.
    lum = sum(k * np.nan_to_num(chans[c].astype(np.float64), nan=0.0, posinf=0.0, neginf=0.0).clip(0)
              for k, c in zip((0.2126, 0.7152, 0.0722), CHANNELS))
    q = max(1, h // 4)
    return {
        "channels": per,
        "negative_total": sum(per[c]["negative"] for c in CHANNELS),
        "non_finite_total": sum(per[c]["non_finite"] for c in CHANNELS),
        "pixel_sha256": pixel_sha256(chans),
        "samples": samples,
        "luminance_top_quarter": float(lum[:q].mean()),
        "luminance_bottom_quarter": float(lum[-q:].mean()),
    }


# --------------------------------------------------------------------------- main


def convert(pkg: Package, name: str, out_dir: str) -> dict:
    rel = f"hdri/{name}.exr.js"
    where = pkg.describe(rel)
    if not pkg.has(rel):
        raise Refusal(f"{where}: no such map in {pkg.name}@{pkg.version}; it has: {', '.join(pkg.hdri_names())}")
    js = pkg.read(rel)
    data = exr_bytes_from_module(js, where)
    header, chans = read_exr(data, where)
    w, h, dtype = check_image(header, chans, where)

    exr_path = os.path.join(out_dir, f"{name}.exr")
    write_exr(exr_path, chans)
    try:
        with open(exr_path, "rb") as f:
            back_header, back = read_exr(f.read(), exr_path)
        check_image(back_header, back, exr_path)
        if back_header["compression"] != OpenEXR.ZIP_COMPRESSION:
            raise Refusal(f"{exr_path}: written with {back_header['compression']}, not ZIP")
        for c in CHANNELS:
            if back[c].dtype != chans[c].dtype or not np.array_equal(bits(back[c]), bits(chans[c])):
                raise Refusal(f"{exr_path}: channel {c} read back differs from the decoded source {where}")
    except Refusal:
        os.remove(exr_path)  # never leave a file that failed its check
        raise

    st = stats_for(chans, w, h)
    with open(exr_path, "rb") as f:
        exr_sha = hashlib.sha256(f.read()).hexdigest()
    doc = {
        "source": {
            "package": pkg.name,
            "version": pkg.version,
            "license": pkg.license,
            "file": rel,
            "file_sha256": hashlib.sha256(js).hexdigest(),
            "source_compression": str(header["compression"]).split(".")[-1].replace(":", ""),
            "tarball_sha256": pkg.tarball_sha256,
        },
        "file": f"{name}.exr",
        "file_sha256": exr_sha,
        "file_bytes": os.path.getsize(exr_path),
        "compression": "ZIP_COMPRESSION",
        "pixel_type": "half" if dtype == np.float16 else "float",
        "width": w,
        "height": h,
        **st,
    }
    with open(os.path.join(out_dir, f"{name}.stats.json"), "w") as f:
        json.dump(doc, f, indent=2, allow_nan=False)
        f.write("\n")
    return doc


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description="Convert @pmndrs/assets hdri/<name>.exr.js (DWAB EXR) to ZIP EXR + stats JSON, bit-exactly.")
    ap.add_argument("--package", required=True, help="npm pack tarball of @pmndrs/assets, or its unpacked folder")
    ap.add_argument("--out", default="assets/env", help="output folder (default assets/env)")
    ap.add_argument("--expect-version", help="refuse unless the package has this version")
    ap.add_argument("--list", action="store_true", help="list the package's hdri names and exit")
    ap.add_argument("names", nargs="*", help="map names, e.g. studio sunset forest")
    a = ap.parse_args(argv)
    try:
        pkg = Package(a.package)
        if a.expect_version and pkg.version != a.expect_version:
            raise Refusal(f"{pkg.describe('package.json')}: version {pkg.version}, expected {a.expect_version}")
        if a.list:
            print("\n".join(pkg.hdri_names()))
            return 0
        if not a.names:
            ap.error("give at least one map name (or --list)")
        os.makedirs(a.out, exist_ok=True)
        for name in a.names:
            d = convert(pkg, name, a.out)
            ch = d["channels"]
            print(f"{name}: {d['width']}x{d['height']} {d['pixel_type']} -> {os.path.join(a.out, name + '.exr')} "
                  f"({d['file_bytes']} bytes); negative {d['negative_total']}, non-finite {d['non_finite_total']}; "
                  "mean R G B " + " ".join(f"{ch[c]['mean']:.5f}" for c in CHANNELS))
    except Refusal as e:
        print(f"convert_hdri: error: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
