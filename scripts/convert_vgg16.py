#!/usr/bin/env python3
"""Write torchvision's pretrained VGG-16 as the weight file of travatar's
perceptual loss (crates/train/src/loss/vgg.rs).

The file is the safetensors layout restricted to float32 (see
crates/train/src/loss/tensor_file.rs):

    8 bytes   N = header length, unsigned 64-bit little endian
    N bytes   JSON: {"features.0.weight": {"dtype": "F32", "shape": [64, 3, 3, 3],
                      "data_offsets": [begin, end]}, ..., "__metadata__": {...}}
              padded with spaces to a multiple of 8
    rest      each tensor's float32 values, row-major, little endian, at
              [begin, end) from the end of the header

It holds `features.{i}.weight` and `features.{i}.bias` for the ten
convolutions up to relu4_3 (i = 0 2 5 7 10 12 14 17 19 21), with
torchvision's names and shapes. Needs torch and torchvision only (the
safetensors package is not required); the weights come from torchvision's
cache or download (`VGG16_Weights.IMAGENET1K_V1`), or from a state-dict file
given with --state-dict.

    python scripts/convert_vgg16.py --out vgg16.safetensors
    travatar-train fit ... --vgg-weights vgg16.safetensors
"""

import argparse
import json
import struct
import sys

CONVS = [0, 2, 5, 7, 10, 12, 14, 17, 19, 21]


def load_state_dict(path):
    import torch

    if path:
        sd = torch.load(path, map_location="cpu")
        if "state_dict" in sd:
            sd = sd["state_dict"]
        return sd
    import torchvision

    weights = torchvision.models.VGG16_Weights.IMAGENET1K_V1
    return torchvision.models.vgg16(weights=weights).state_dict()


def write(path, tensors, metadata):
    header = {"__metadata__": metadata}
    offset = 0
    blobs = []
    for name, t in tensors:
        data = t.detach().cpu().float().contiguous().numpy().astype("<f4").tobytes()
        header[name] = {
            "dtype": "F32",
            "shape": list(t.shape),
            "data_offsets": [offset, offset + len(data)],
        }
        offset += len(data)
        blobs.append(data)
    head = json.dumps(header, separators=(",", ":")).encode("utf-8")
    head += b" " * (-len(head) % 8)
    with open(path, "wb") as f:
        f.write(struct.pack("<Q", len(head)))
        f.write(head)
        for b in blobs:
            f.write(b)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True, help="output file (.safetensors)")
    ap.add_argument("--state-dict", help="a torchvision vgg16 state dict (.pth) instead of the download")
    args = ap.parse_args()
    sd = load_state_dict(args.state_dict)
    tensors = []
    for i in CONVS:
        for kind in ("weight", "bias"):
            name = f"features.{i}.{kind}"
            if name not in sd:
                sys.exit(f"error: the state dict has no {name}: is it torchvision's vgg16?")
            tensors.append((name, sd[name]))
    write(args.out, tensors, {"source": "torchvision vgg16 IMAGENET1K_V1", "layers": "features.0-22 (relu4_3)"})
    print(f"wrote {args.out}: {len(tensors)} tensors")


if __name__ == "__main__":
    main()
