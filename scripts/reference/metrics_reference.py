#!/usr/bin/env python3
"""Reference numbers for `travatar_core::metrics`, computed with scikit-image.

Builds a few deterministic images from a closed-form formula (no RNG, so the
Rust test `metrics::tests::reference` rebuilds exactly the same pixels), and
prints MAE (0..255 scale), PSNR (data range 1) and SSIM (skimage's
`structural_similarity` with `gaussian_weights=True, data_range=1.0,
channel_axis=-1`), with and without a mask, as Rust source to paste into that
test.

Run (the venv lives outside the repository):

    python3 -m venv /work/venv-ref && /work/venv-ref/bin/pip install scikit-image numpy
    /work/venv-ref/bin/python scripts/reference/metrics_reference.py

The masked numbers are the project's own definition (skimage has no mask),
computed here from skimage's full SSIM map: the map is cropped by 5 pixels on
each side and averaged over the masked pixels of the cropped region and all
channels; MAE and PSNR average over the masked pixels and all channels.
"""

import numpy as np
import skimage
from skimage.metrics import peak_signal_noise_ratio, structural_similarity


def pattern(h, w, c, phase, noise):
    """The image formula; `metrics::tests::pattern` in Rust is the same."""
    y, x, ch = np.meshgrid(
        np.arange(h, dtype=np.float64),
        np.arange(w, dtype=np.float64),
        np.arange(c, dtype=np.float64),
        indexing="ij",
    )
    v = (
        0.5
        + 0.35 * np.sin(0.37 * x + 0.23 * y + 1.1 * ch + phase) * np.cos(0.11 * x - 0.19 * y + 0.5 * ch)
        + noise * np.sin(1.9 * x + 2.9 * y + 0.7 * ch)
    )
    # Stored as f32, as `ImageView` holds it; skimage then works in f64.
    return v.astype(np.float32).astype(np.float64)


def mask_of(h, w):
    """The mask formula; `metrics::tests::mask_of` in Rust is the same."""
    y, x = np.meshgrid(np.arange(h), np.arange(w), indexing="ij")
    return (x + 2 * y) % 3 != 0


# (h, w, c, phase_b, noise_a, noise_b)
CASES = [
    (13, 17, 1, 0.4, 0.0, 0.08),
    (11, 11, 1, 0.2, 0.03, 0.0),
    (24, 32, 3, 0.3, 0.05, 0.1),
    (40, 29, 3, 1.0, 0.0, 0.15),
]

print(f"// scikit-image {skimage.__version__}, numpy {np.__version__}")
print("// (h, w, c, phase_b, noise_a, noise_b, mae, psnr, ssim, mae_masked, psnr_masked, ssim_masked)")
for h, w, c, phase_b, noise_a, noise_b in CASES:
    a = pattern(h, w, c, 0.0, noise_a)
    b = pattern(h, w, c, phase_b, noise_b)
    ssim, smap = structural_similarity(
        a, b, gaussian_weights=True, data_range=1.0, channel_axis=-1, full=True
    )
    psnr = peak_signal_noise_ratio(a, b, data_range=1.0)
    mae = np.mean(np.abs(a - b)) * 255.0
    m = mask_of(h, w)
    d = (a - b)[m]
    mae_m = np.mean(np.abs(d)) * 255.0
    psnr_m = 10.0 * np.log10(1.0 / np.mean(d * d))
    inner = m[5:-5, 5:-5]
    # None: the mask selects no pixel of the cropped map (Rust gives an error).
    ssim_m = f"Some({float(smap[5:-5, 5:-5, :][inner].mean(dtype=np.float64))!r})" if inner.any() else "None"
    vals = ", ".join(repr(float(v)) for v in [mae, psnr, ssim, mae_m, psnr_m])
    print(f"({h}, {w}, {c}, {phase_b!r}, {noise_a!r}, {noise_b!r}, {vals}, {ssim_m}),")
