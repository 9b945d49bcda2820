#!/usr/bin/env python3
"""One labelled frame per wall: brickseg against scikit-learn's random forest on the same labels.

For each photo (default: the 24 real patches of ../shared/real-photos with their masks in
labels/), the right fifth of its mask's labelled columns is the scored block
(classify::train::labelled_test_block_start) and the left four fifths are the labels both sides
get:

- brickseg: `train --images` on the photo with the scored block unlabelled, so it never sees
  those pixels (`train` holds out the right fifth of what is left for the models' test scores,
  the fusion weights), then `segment` with a copy of the daemon's config (fusion, cleaning,
  plausibility) and the new bundle; its fused mask is scored;
- scikit-learn: RandomForestClassifier(n_estimators=10, max_depth=10) on the HSV of every
  training pixel (Pillow's HSV), predicting the scored block; run only when scikit-learn is
  installed (`pip install scikit-learn numpy pillow`), and the table says when it was not.

Scored on the test block's labelled pixels (the mask's 128 left out): F1 with brick positive,
and brick called mortar as a share of those pixels. The photos are GPL-3.0: this measures on
them; nothing trained here is kept.

    python3 tests/fewshot/compare.py --brickseg target/release/brickseg
"""

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time

try:
    import numpy as np
    from PIL import Image
except ImportError:
    sys.exit("tests/fewshot/compare.py scores masks with numpy and Pillow: pip install numpy pillow")

try:
    from sklearn.ensemble import RandomForestClassifier
except ImportError:
    RandomForestClassifier = None

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def test_block_start(width):
    """classify::train::test_block_start: the right fifth of `width` columns."""
    return width - min(max(width // 5, 1), max(width - 1, 0))


def labelled_test_block_start(mask):
    """classify::train::labelled_test_block_start: the right fifth of the labelled columns."""
    cols = np.nonzero((mask != 128).any(axis=0))[0]
    if len(cols) == 0:
        return test_block_start(mask.shape[1])
    return int(cols[0]) + test_block_start(int(cols[-1] - cols[0] + 1))


def scores(pred_brick, truth):
    """F1 (brick positive) and brick-called-mortar share over the labelled pixels."""
    lab = truth != 128
    t = truth[lab] == 255
    p = pred_brick[lab]
    tp = np.sum(p & t)
    fp = np.sum(p & ~t)
    fn = np.sum(~p & t)
    f1 = 2 * tp / max(2 * tp + fp + fn, 1)
    return f1, fn / max(lab.sum(), 1), int(lab.sum())


def brickseg_run(exe, config, photo, truth, start, work, train_args):
    """Trains on the photo with its mask's columns from `start` on unlabelled (128), so the
    scored block is never seen: `train` holds out the right fifth of what is left for the
    models' test scores (the fusion weights), then `segment` runs the new bundle."""
    folder = os.path.join(work, "wall")
    os.makedirs(folder)
    name = os.path.splitext(os.path.basename(photo))[0]
    shutil.copy(photo, os.path.join(folder, name + ".png"))
    train = truth.copy()
    train[:, start:] = 128
    Image.fromarray(train).save(os.path.join(folder, name + ".mask.png"))
    bundle = os.path.join(work, "wall.json")
    t0 = time.monotonic()
    subprocess.run(
        [exe, "train", "--images", folder, "--no-depth", "--seed", "1", "--out", bundle]
        + ([] if any(a.startswith("--colour") for a in train_args) else ["--colour", "frame-normalised"])
        + train_args,
        check=True, capture_output=True, cwd=ROOT)
    seconds = time.monotonic() - t0
    out = os.path.join(work, "seg")
    r = subprocess.run(
        [exe, "segment", "--in", os.path.join(folder, name + ".png"), "--models", bundle,
         "--config", config, "--out", out],
        check=True, capture_output=True, text=True, cwd=ROOT)
    fused = np.array(Image.open(os.path.join(out, name + ".fused.png")).convert("L")) != 0
    return fused, seconds, "fail-safe" in r.stdout


def sklearn_run(photo_rgb, truth, start):
    hsv = np.array(Image.fromarray(photo_rgb).convert("HSV"), dtype=np.float32) / 255.0
    train = truth.copy()
    train[:, start:] = 128
    lab = train != 128
    forest = RandomForestClassifier(n_estimators=10, max_depth=10, random_state=1)
    forest.fit(hsv[lab], train[lab] == 255)
    pred = forest.predict(hsv[:, start:].reshape(-1, 3)).reshape(truth.shape[0], -1)
    return pred.astype(bool)


# The per-wall settings (`--per-wall`): the shipped UNet left out (it vetoes mortar of walls it
# was not trained for), the paper's threshold, fusion weights from the held-out block's scores
# at a low temperature, no plausibility check. (The cleaning is the daemon's, which `segment`
# scales to the photo's size.)
PER_WALL_DROP = ["unet"]
PER_WALL_SET = ["fusion.threshold=140.0", "fusion.score_temperature=0.01",
                "fusion.plausibility.enabled=false"]


def edited_config(config, drops, sets, work):
    """A copy of `config` (and the files beside it) in `work` with the sections in `drops` left
    out and each `SECTION.KEY=VALUE` of `sets` written; the capture path made absolute."""
    src = os.path.dirname(os.path.join(ROOT, config))
    for f in os.listdir(src):
        if f.endswith((".toml", ".json", ".onnx")):
            shutil.copy(os.path.join(src, f), work)
    lines = open(os.path.join(ROOT, config)).read().splitlines()
    pending = {}
    for s in sets:
        key, _, value = s.partition("=")
        section, _, name = key.rpartition(".")
        if not section or not value:
            sys.exit(f"--set {s!r}: expected SECTION.KEY=VALUE")
        pending[(section, name)] = value
    out, section, dropped = [], "", set()
    for line in lines:
        head = line.split("#")[0].strip()
        if head.startswith("[") and head.endswith("]"):
            section = head.strip("[]")
            dropped.update(d for d in drops if d in (section, section.split(".")[0]))
        if section in drops or section.split(".")[0] in drops:
            continue
        name = head.partition("=")[0].strip()
        if (section, name) in pending and "=" in head:
            line = f"{name} = {pending.pop((section, name))}"
        elif section == "source" and name == "path":
            path = head.partition("=")[2].strip().strip('"')
            line = f'path = "{os.path.normpath(os.path.join(src, path))}"'
        out.append(line)
    if pending:
        sys.exit(f"--set: no such key in {config}: {', '.join(f'{a}.{b}' for a, b in pending)}")
    if set(drops) - dropped:
        sys.exit(f"--drop: no such section in {config}: {', '.join(sorted(set(drops) - dropped))}")
    path = os.path.join(work, os.path.basename(config))
    with open(path, "w") as f:
        f.write("\n".join(out) + "\n")
    return path


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--brickseg", default=os.path.join(ROOT, "target/release/brickseg"))
    ap.add_argument("--photos", default=os.path.join(ROOT, "../shared/real-photos"))
    ap.add_argument("--masks", default=None, help="default: PHOTOS/labels")
    ap.add_argument("--config", default="config/brickseg.toml",
                    help="the daemon config segment runs with (from the repository root)")
    ap.add_argument("--drop", action="append", default=[],
                    help="a section of the config to leave out (repeatable), e.g. --drop unet")
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                    help="a setting of the config to change (repeatable), e.g. --set fusion.threshold=140.0")
    ap.add_argument("--per-wall", action="store_true",
                    help="the per-wall settings: --drop " + " --drop ".join(PER_WALL_DROP)
                    + " --set " + " --set ".join(PER_WALL_SET))
    ap.add_argument("--only", action="append", help="photo stems (repeatable)")
    ap.add_argument("--json", help="also write the rows as JSON")
    ap.add_argument("--train-arg", action="append", default=[],
                    help="one more argument for brickseg train (repeatable), e.g. --train-arg=--per-frame=8000")
    args = ap.parse_args()
    if args.per_wall:
        args.drop += PER_WALL_DROP
        args.set += PER_WALL_SET
    config_dir = tempfile.TemporaryDirectory()
    config = args.config
    if args.drop or args.set:
        config = edited_config(args.config, args.drop, args.set, config_dir.name)
        print(f"config: {args.config}" + "".join(f" --drop {d}" for d in args.drop)
              + "".join(f" --set {s}" for s in args.set))
    masks = args.masks or os.path.join(args.photos, "labels")
    stems = args.only or sorted(
        f[:-9] for f in os.listdir(masks) if f.endswith(".mask.png"))
    if RandomForestClassifier is None:
        print("scikit-learn is not installed: its column is left empty (pip install scikit-learn)")
    rows = []
    print(f"{'photo':>14} {'brickseg F1':>11} {'b->m':>7} {'train s':>7} {'sklearn F1':>10} {'b->m':>7} {'test px':>8}")
    for stem in stems:
        photo = os.path.join(args.photos, stem + ".png")
        mask = os.path.join(masks, stem + ".mask.png")
        rgb = np.array(Image.open(photo).convert("RGB"))
        truth = np.array(Image.open(mask).convert("L"))
        start = labelled_test_block_start(truth)
        with tempfile.TemporaryDirectory() as work:
            try:
                fused, seconds, failsafe = brickseg_run(
                    args.brickseg, config, photo, truth, start, work, args.train_arg)
            except subprocess.CalledProcessError as e:
                why = (e.stderr or b"").decode(errors="replace").strip().splitlines()[-1:]
                print(f"{stem:>14} brickseg {e.cmd[1]} failed: {' '.join(why)}")
                continue
        ours = scores(fused[:, start:], truth[:, start:])
        row = {"photo": stem, "brickseg_f1": ours[0], "brickseg_brick_as_mortar": ours[1],
               "train_seconds": seconds, "fail_safe": failsafe, "test_pixels": ours[2]}
        theirs = None
        if RandomForestClassifier is not None:
            theirs = scores(sklearn_run(rgb, truth, start), truth[:, start:])
            row.update({"sklearn_f1": theirs[0], "sklearn_brick_as_mortar": theirs[1]})
        rows.append(row)
        sk = f"{theirs[0]:>10.4f} {100 * theirs[1]:>6.2f}%" if theirs else f"{'-':>10} {'-':>7}"
        flag = " (sent as the fail-safe)" if failsafe else ""
        print(f"{stem:>14} {ours[0]:>11.4f} {100 * ours[1]:>6.2f}% {seconds:>7.1f} {sk} {ours[2]:>8}{flag}")
    n = len(rows)
    if n:
        mean = lambda k: sum(r[k] for r in rows) / n
        line = f"{'mean':>14} {mean('brickseg_f1'):>11.4f} {100 * mean('brickseg_brick_as_mortar'):>6.2f}% {mean('train_seconds'):>7.1f}"
        if RandomForestClassifier is not None:
            ahead = sum(r["brickseg_f1"] > r["sklearn_f1"] for r in rows)
            line += f" {mean('sklearn_f1'):>10.4f} {100 * mean('sklearn_brick_as_mortar'):>6.2f}%   brickseg ahead on {ahead} of {n}"
        print(line)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
