#!/usr/bin/env python3
"""The face tracker driving an avatar, as one picture (docs/face-tracking.png).

    travatar-capture synth --preset small --frames 120 --train-light env --out DATASET
    cargo build --release -p travatar-capture && cargo build --example puppet
    python3 scripts/face_drive_sheet.py DATASET [--package assets/demo/avatar.travatar]
        [--out docs/face-tracking.png] [--camera 400001]

For a few moments of the synthetic performance (the end of its neutral
segment, the fullest frame of jaw_open, smile, blink and wink_left), one
column each: the frontal camera's frame as `travatar-capture track --overlay`
draws it (the tracker's region and landmarks, and the weights it reads as
bars), and under it the avatar driven by those weights, rendered by the
plugin (`puppet --csv` headless, from the front, under the studio map).

The frames are made what a camera gives (99.5th percentile to white, sRGB, 8
bits) and tracked unsmoothed, calibrated on the neutral segment, like
scripts/face_synth_eval.py; the tracker writes a Live Link Face CSV, which the
puppet example plays at the chosen frames' times (`--at`). Needs numpy and
Pillow.
"""

import argparse
import csv
import json
import os
import subprocess
import sys
import tempfile

import numpy as np
from PIL import Image, ImageDraw

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from face_synth_eval import srgb_frames  # noqa: E402

# (segment, the ground-truth weight whose fullest frame stands for it)
MOMENTS = [
    ("neutral", None),
    ("jaw_open", "jawOpen"),
    ("smile", "mouthSmileLeft"),
    ("blink", "eyeBlinkLeft"),
    ("wink_left", "eyeBlinkLeft"),
]
AVATAR_SIDE = 256


def pick_frames(dataset):
    frames = [json.loads(line) for line in open(os.path.join(dataset, "frames.jsonl"))]
    with open(os.path.join(dataset, "blendshapes.csv")) as fh:
        rows = list(csv.reader(fh))
    names, truth = rows[0], np.array([[float(v) for v in r] for r in rows[1:]])
    picked = []
    for segment, weight in MOMENTS:
        idx = [f["index"] for f in frames if f["segment"] == segment]
        if not idx:
            sys.exit(f"{dataset}: the performance has no {segment} segment")
        if weight is None:
            picked.append((segment, idx[-1]))
        else:
            col = names.index(weight)
            picked.append((segment, max(idx, key=lambda i: truth[i, col])))
    neutral = [f["index"] for f in frames if f["segment"] == "neutral"]
    return picked, len(neutral)


def run(cmd):
    done = subprocess.run(cmd, capture_output=True, text=True)
    if done.returncode != 0:
        sys.exit(f"{' '.join(cmd)} failed:\n{done.stdout}\n{done.stderr}")
    return done


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("dataset")
    p.add_argument("--package", default="assets/demo/avatar.travatar")
    p.add_argument("--out", default="docs/face-tracking.png")
    p.add_argument("--camera", default="400001")
    p.add_argument("--capture", default="target/release/travatar-capture")
    p.add_argument("--puppet", default="target/debug/examples/puppet")
    a = p.parse_args()
    picked, n_neutral = pick_frames(a.dataset)
    with tempfile.TemporaryDirectory() as tmp:
        frames, overlay, renders = (os.path.join(tmp, d) for d in ("frames", "overlay", "puppet"))
        os.makedirs(frames)
        names = srgb_frames(os.path.join(a.dataset, "images", a.camera), frames)
        clip = os.path.join(tmp, "clip.csv")
        fps = 30.0
        done = run([a.capture, "track", "--images", frames, "--out", clip, "--fps", str(fps),
                    "--calibrate", str(n_neutral), "--raw", "--overlay", overlay])
        print(done.stderr.strip().splitlines()[-1])
        times = ",".join(f"{i / fps:.6f}" for _, i in picked)
        run([a.puppet, a.package, "--csv", clip, "--headless", "--at", times, "--out", renders,
             "--size", f"{AVATAR_SIDE}x{AVATAR_SIDE}"])
        tiles = []
        for k, (segment, i) in enumerate(picked):
            top = Image.open(os.path.join(overlay, f"{i:06d}.png")).convert("RGB")
            avatar = Image.open(os.path.join(renders, f"puppet_{k:04d}.png")).convert("RGB")
            w = top.width
            col = Image.new("RGB", (w, top.height + AVATAR_SIDE), (24, 24, 24))
            col.paste(top, (0, 0))
            col.paste(avatar, ((w - AVATAR_SIDE) // 2, top.height))
            ImageDraw.Draw(col).text((6, top.height + 4), f"{segment} (frame {i})", fill=(230, 230, 230))
            tiles.append(col)
        sheet = Image.new("RGB", (sum(t.width for t in tiles), tiles[0].height), (24, 24, 24))
        x = 0
        for t in tiles:
            sheet.paste(t, (x, 0))
            x += t.width
        tmp_out = a.out + ".tmp.png"
        sheet.save(tmp_out)
        os.replace(tmp_out, a.out)
    print(f"wrote {a.out}: {', '.join(f'{s} (frame {i})' for s, i in picked)} of {len(names)} frames")


if __name__ == "__main__":
    main()
