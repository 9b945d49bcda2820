#!/usr/bin/env python3
"""Train brickseg's UNet (the eighth classifier) on exported synthetic frames, export it to ONNX.

The recipe is the paper's (Kajatin & Nalpantidis 2020, Table 1 row "UNet"; summarised in
../shared/paper-method.md): RGB in, brick probability out, learning rate 0.005 cut by 20 % every
4 epochs, brick pixels' loss weight cut by 65 % (weight 0.35 against mortar's 1.0, since there is
about 3x more brick than mortar), small batches, and the paper's augmentations (flips, contrast and
brightness changes). What differs, and why, is in README.md next to this file.

The network runs at a quarter of the D435's 848x480 colour resolution (212x120), the size the
Rust side (src/unet/mod.rs) feeds it: the frame is shrunk with exactly the bilinear resize of
src/preprocess/tiles.rs (half-pixel centres, f32, rounded to u8), and its probability is
quantised to u8 and enlarged back with the same resize. `bilinear_u8` below is that function in
numpy, so the accuracy measured here at full resolution is the accuracy of the Rust path.

Input data, found anywhere under --train and --test: frames written by `brickseg capture
export` (`<stem>_color.png` RGB8 848x480 and `<stem>_mask.png` grey: 255 brick, 0 mortar, 128
ignore; src/capture/images.rs) and photo folders as `brickseg synth-photos` writes them (`NAME.png`
with `NAME.mask.png`, the same grey levels, or brickseg's 0 mortar / 1 brick / 255 ignore). Each
frame is shrunk to the working size the Rust side picks for its size (`free_working_size`: the
whole factor that brings it nearest 212x120; 848x480 and 424x240 both give 212x120).

With `--colour frame_normalised` the working-size image is passed through brickseg's frame
normaliser (src/preprocess/normalise.rs: per channel, median to 128 and one robust standard
deviation to 16 levels; `normalise_u8` below is that function in numpy) before it is divided by
255, and the model says so in its ONNX metadata (`colour_input`), which the Rust loader reads.

Outputs: the ONNX model (opset 13, input 1x3xHxW float32 / 255, NCHW, H and W free (multiples of
4), 212x120 for a D435 frame; output 1x1xHxW sigmoid probability), a JSON training log with
per-epoch loss and test metrics, and a parity fixture (inputs plus onnxruntime's outputs) for
tests/unet.rs.
"""

import argparse
import glob
import io
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
import torch
import torch.nn as nn
from PIL import Image, ImageFilter

# D435 colour stream size used by brickseg (paper: streams at 848x480).
FULL_W, FULL_H = 848, 480
# Working size of a D435 frame: a quarter on each side. Divisible by 4 for the network's two
# 2x2 poolings. Other sizes: `free_working_size` (src/unet/mod.rs FREE_AREA, SIZE_STEP).
NET_W, NET_H = 212, 120
SIZE_STEP = 4
# src/preprocess/normalise.rs
NORM_CENTRE, NORM_SCALE, MAD_TO_SIGMA, MIN_SPREAD = 128.0, 16.0, 1.4826, 2.0
COLOURS = ("absolute", "frame_normalised")
# Mask values in the exported PNG (src/capture/images.rs mask_to_png_value).
PNG_BRICK, PNG_MORTAR, PNG_IGNORE = 255, 0, 128
# Paper: brick pixels' loss weight reduced by 65 %.
BRICK_WEIGHT = 1.0 - 0.65
# Paper: learning rate 0.005, reduced by 20 % every 4 epochs.
LR, LR_STEP_EPOCHS, LR_GAMMA = 0.005, 4, 0.8
# tract-onnx 0.23 registers Conv, ConvTranspose, MaxPool, BatchNormalization, Relu, Concat,
# Sigmoid for this opset (../shared/rust-crates.md section 2.1).
OPSET = 13


# ---------------------------------------------------------------------------------------------
# Resizing exactly as src/preprocess/tiles.rs does it.


def _taps(d_len, s_len):
    """Per destination index: source indices i0, i1 and the weight of i1 (tiles.rs `taps`)."""
    scale = np.float32(s_len) / np.float32(d_len)
    d = np.arange(d_len, dtype=np.float32)
    s = np.maximum((d + np.float32(0.5)) * scale - np.float32(0.5), np.float32(0.0))
    i0 = np.minimum(np.floor(s).astype(np.int64), s_len - 1)
    i1 = np.minimum(i0 + 1, s_len - 1)
    return i0, i1, (s - i0.astype(np.float32)).astype(np.float32)


def bilinear(img, dw, dh):
    """Bilinear resize of an HxW or HxWxC array in f32 (tiles.rs `resize_bilinear` for f32)."""
    sh, sw = img.shape[:2]
    x0, x1, fx = _taps(dw, sw)
    y0, y1, fy = _taps(dh, sh)
    p = img.astype(np.float32)
    if p.ndim == 3:
        fx = fx[None, :, None]
        fy = fy[:, None, None]
    else:
        fx = fx[None, :]
        fy = fy[:, None]
    top = p[y0][:, x0] + (p[y0][:, x1] - p[y0][:, x0]) * fx
    bot = p[y1][:, x0] + (p[y1][:, x1] - p[y1][:, x0]) * fx
    return top + (bot - top) * fy


def to_u8(v):
    """tiles.rs `Interpolate for u8`: (v + 0.5) clamped to 0..255, truncated."""
    return np.clip(v + np.float32(0.5), 0.0, 255.0).astype(np.uint8)


def bilinear_u8(img, dw, dh):
    return to_u8(bilinear(img, dw, dh))


def free_working_size(w, h):
    """src/unet/mod.rs `free_working_size`: shrink by the whole factor f >= 1 that brings the
    area nearest NET_W x NET_H, round each side to a multiple of SIZE_STEP (down if it would pass
    the frame's)."""
    f = max(1.0, float(np.round(np.sqrt(w * h / float(NET_W * NET_H)))))

    def side(n):
        steps = n / f / SIZE_STEP
        s = int(_round_half_away(steps)) * SIZE_STEP
        if s > n:
            s = int(np.floor(steps)) * SIZE_STEP
        return s

    return side(w), side(h), f


def _round_half_away(x):
    """Rust's f64::round: halves away from zero (numpy rounds halves to even)."""
    x = np.asarray(x, dtype=np.float64)
    return np.sign(x) * np.floor(np.abs(x) + 0.5)


def normalise_u8(img):
    """src/preprocess/normalise.rs `normalise_reference` on an HxWx3 u8 image: per channel the
    lower median m and the lower median d of |v - m|, then
    clamp(round(128 + 16 (v - m) / max(1.4826 d, 2)), 0, 255)."""
    flat = img.reshape(-1, 3)
    n = flat.shape[0]
    rank = (n - 1) // 2
    out = np.empty_like(flat)
    for c in range(3):
        v = flat[:, c].astype(np.int64)
        m = np.sort(v)[rank]
        d = np.sort(np.abs(v - m))[rank]
        spread = max(MAD_TO_SIGMA * float(d), MIN_SPREAD)
        x = NORM_CENTRE + NORM_SCALE * (v - m).astype(np.float64) / spread
        out[:, c] = np.clip(_round_half_away(x), 0, 255).astype(np.uint8)
    return out.reshape(img.shape)


def prob_to_u8(p):
    """Network probability (0..1) to the u8 plane the Rust side upsamples (src/unet `quantise`)."""
    return to_u8(p.astype(np.float32) * np.float32(255.0))


# ---------------------------------------------------------------------------------------------
# Data


def find_frames(root):
    """(colour, mask) paths under `root`, sorted: in a folder of `capture export`'s
    `*_color.png` those with their `*_mask.png`, in any other folder every `NAME.png` but
    masks and depth with its `NAME.mask.png`."""
    pairs = []
    for folder in sorted({Path(p).parent for p in glob.glob(os.path.join(root, "**", "*.png"), recursive=True)}):
        pngs = sorted(folder.glob("*.png"))
        exported = [p for p in pngs if p.name.endswith("_color.png")]
        if exported:
            pairs += [(p, p.with_name(p.name.replace("_color.png", "_mask.png"))) for p in exported]
        else:
            photos = [p for p in pngs if not p.name.endswith((".mask.png", ".depth.png"))]
            pairs += [(p, p.with_name(p.name[: -len(".png")] + ".mask.png")) for p in photos]
    return pairs


def load_frames(root):
    """Every frame with its mask under `root` (see the module doc), at its working size."""
    frames = []
    for color, mask_path in find_frames(root):
        if not mask_path.exists():
            sys.exit(f"{mask_path}: missing (every training frame needs its ground truth)")
        rgb = np.array(Image.open(color).convert("RGB"))
        png = np.array(Image.open(mask_path))
        fh, fw = rgb.shape[:2]
        if png.shape != (fh, fw):
            sys.exit(f"{mask_path}: {png.shape}, its photo is {fh}x{fw}")
        if (png == 1).any():
            # brickseg's values: 0 mortar, 1 brick, 255 ignore.
            png = np.select([png == 0, png == 1], [PNG_MORTAR, PNG_BRICK], PNG_IGNORE).astype(np.uint8)
        bad = ~np.isin(png, (PNG_BRICK, PNG_MORTAR, PNG_IGNORE))
        if bad.any():
            sys.exit(f"{mask_path}: grey levels other than 0, 128, 255")
        nw, nh, f = free_working_size(fw, fh)
        k = int(f)
        if nw * k != fw or nh * k != fh:
            sys.exit(f"{color}: {fw}x{fh} is not its working size {nw}x{nh} times a whole factor")
        small = bilinear_u8(rgb, nw, nh)
        valid = png != PNG_IGNORE
        brick = png == PNG_BRICK
        # Per kxk block of the full frame: the brick fraction among valid pixels (a soft target)
        # and the valid fraction (the pixel's weight), so the reduced-resolution loss sees the
        # mortar joints' true width instead of an aliased nearest-neighbour sample.
        blk = lambda a: a.reshape(nh, k, nw, k).mean(axis=(1, 3))
        vfrac = blk(valid.astype(np.float32))
        bfrac = blk((brick & valid).astype(np.float32))
        target = np.where(vfrac > 0, bfrac / np.maximum(vfrac, 1e-6), 0.0).astype(np.float32)
        frames.append(
            {
                "name": os.path.relpath(str(color)[: -len(".png")].removesuffix("_color"), root),
                "small": small,
                "target": target,
                "vfrac": vfrac,
                "full_mask": np.where(valid, brick.astype(np.uint8), 255).astype(np.uint8),
            }
        )
    if not frames:
        sys.exit(f"{root}: no frames found")
    return frames


def net_input(small_u8, colour):
    """The working-size u8 image as the network sees it: normalised for `frame_normalised`."""
    return normalise_u8(small_u8) if colour == "frame_normalised" else small_u8


def to_tensor(small_u8):
    """HxWx3 u8 (already in the network's colour) to 1x3xHxW float32 in 0..1: the network's
    input (src/unet `run_network_on_small`)."""
    return torch.from_numpy(small_u8.astype(np.float32).transpose(2, 0, 1)[None] / np.float32(255.0))


def zoom(rng, x, t, w, max_zoom):
    """Half the time, a random window 1/z of the image's sides (z uniform in 1..max_zoom)
    enlarged back to its size: walls seen closer than the training frames (photos at 1-2 bricks
    across, the D435 at 100 mm). x: 3xHxW, t and w: HxW; bilinear for all three."""
    if max_zoom <= 1.0 or rng.random() < 0.5:
        return x, t, w
    _, h, wd = x.shape
    z = rng.uniform(1.0, max_zoom)
    ch, cw = max(4, int(round(h / z))), max(4, int(round(wd / z)))
    y0, x0 = rng.integers(0, h - ch + 1), rng.integers(0, wd - cw + 1)
    crop = lambda a: a[..., y0 : y0 + ch, x0 : x0 + cw]
    xs = bilinear(crop(x).transpose(1, 2, 0), wd, h).transpose(2, 0, 1)
    return xs, bilinear(crop(t), wd, h), bilinear(crop(w), wd, h)


def recolour(rng, x):
    """Half the time, the wall in other colours: its chroma (each pixel less its channel mean)
    turned about the grey axis by a random angle and scaled by 0.3..1.4, then a gamma of
    0.75..1.33 per channel. Red walls become purple, grey, green or yellow ones, with the same
    joints, so the network cannot learn "mortar is the grey part" (x: 3xHxW in 0..1)."""
    if rng.random() < 0.5:
        return x
    theta = rng.uniform(-np.pi, np.pi)
    k = np.ones(3) / np.sqrt(3.0)
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    rot = np.eye(3) + np.sin(theta) * kx + (1.0 - np.cos(theta)) * (kx @ kx)
    grey = x.mean(axis=0, keepdims=True)
    chroma = np.tensordot(rot * rng.uniform(0.3, 1.4), x - grey, axes=1)
    gamma = np.exp(rng.uniform(np.log(0.75), np.log(1.33), 3))[:, None, None]
    return (np.clip(grey + chroma, 0.0, 1.0) ** gamma).astype(np.float32)


def degrade(rng, u8):
    """The camera's and the photo's faults, each a third of the time: Gaussian blur (sigma
    0.3..1.2 working pixels), sensor noise (sigma 1..6 levels), JPEG at quality 30..90
    (u8: 3xHxW)."""
    img = Image.fromarray(np.ascontiguousarray(u8.transpose(1, 2, 0)))
    if rng.random() < 1 / 3:
        img = img.filter(ImageFilter.GaussianBlur(radius=float(rng.uniform(0.3, 1.2))))
    a = np.asarray(img).astype(np.float32)
    if rng.random() < 1 / 3:
        a = a + rng.normal(0.0, rng.uniform(1.0, 6.0), a.shape)
    img = Image.fromarray(np.clip(np.round(a), 0, 255).astype(np.uint8))
    if rng.random() < 1 / 3:
        buf = io.BytesIO()
        img.save(buf, format="JPEG", quality=int(rng.integers(30, 91)))
        img = Image.open(io.BytesIO(buf.getvalue())).convert("RGB")
    return np.asarray(img).transpose(2, 0, 1)


def augment(rng, x, t, w, colour, max_zoom=1.0, wide=False):
    """The paper's augmentations: flips, contrast and brightness changes (x: 3xHxW in 0..1),
    and a zoom (`zoom`); with `wide`, also `recolour` and `degrade`; then the frame normaliser
    for a `frame_normalised` network (which undoes most of the contrast and brightness change,
    as it does on the camera's frames)."""
    x, t, w = zoom(rng, x, t, w, max_zoom)
    if wide:
        x = recolour(rng, x)
    if rng.random() < 0.5:
        x, t, w = x[:, :, ::-1], t[:, ::-1], w[:, ::-1]
    if rng.random() < 0.5:
        x, t, w = x[:, ::-1, :], t[::-1, :], w[::-1, :]
    contrast = rng.uniform(0.7, 1.3)
    brightness = rng.uniform(-0.15, 0.15)
    mean = x.mean()
    x = np.clip((x - mean) * contrast + mean + brightness, 0.0, 1.0)
    # Quantise like a u8 frame would be.
    u8 = np.round(x * 255.0).astype(np.uint8)
    if wide:
        u8 = degrade(rng, u8)
    if colour == "frame_normalised":
        u8 = normalise_u8(u8.transpose(1, 2, 0)).transpose(2, 0, 1)
    x = u8.astype(np.float32) / np.float32(255.0)
    return x, np.ascontiguousarray(t), np.ascontiguousarray(w)


# ---------------------------------------------------------------------------------------------
# Network


def block(cin, cout, dilation=1):
    return nn.Sequential(
        nn.Conv2d(cin, cout, 3, padding=dilation, dilation=dilation, bias=False),
        nn.BatchNorm2d(cout),
        nn.ReLU(inplace=True),
    )


class UNet(nn.Module):
    """Two-level UNet, base `c` channels: c, 2c at the two resolutions, 4c in the bottleneck.

    Sized for tract on one core (about 6 k multiply-adds per input pixel at c = 8); the
    bottleneck's dilated convolutions (dilation 2 and 4, after Yu & Koltun 2016) widen the
    receptive field to about 72 working pixels (288 full-resolution pixels, more than a brick's
    height at 180 mm) for the price of two small convolutions at 1/16 of the pixels, so shadows
    and brick colour are judged in context.
    """

    def __init__(self, c=8):
        super().__init__()
        self.enc0 = nn.Sequential(block(3, c), block(c, c))
        self.enc1 = nn.Sequential(block(c, 2 * c), block(2 * c, 2 * c))
        self.pool = nn.MaxPool2d(2)
        self.bott = nn.Sequential(block(2 * c, 4 * c), block(4 * c, 4 * c, 2), block(4 * c, 4 * c, 4))
        self.up1 = nn.ConvTranspose2d(4 * c, 2 * c, 2, stride=2)
        self.dec1 = nn.Sequential(block(4 * c, 2 * c), block(2 * c, 2 * c))
        self.up0 = nn.ConvTranspose2d(2 * c, c, 2, stride=2)
        self.dec0 = block(2 * c, c)
        self.head = nn.Conv2d(c, 1, 1)

    def forward(self, x):
        e0 = self.enc0(x)
        e1 = self.enc1(self.pool(e0))
        b = self.bott(self.pool(e1))
        d1 = self.dec1(torch.cat([self.up1(b), e1], 1))
        d0 = self.dec0(torch.cat([self.up0(d1), e0], 1))
        return torch.sigmoid(self.head(d0))


class UNetLite(UNet):
    """The same UNet with the working-resolution and half-resolution work cut down: one 3x3
    convolution at the working size on the way down, a 1x1 convolution after the last skip
    connection, one 3x3 convolution after the first. At the working size the convolutions cost
    most (every pixel, and tract pads 8 output channels to its 16-row matrix kernel), so that is
    where the time goes; the receptive field through the bottleneck is nearly unchanged."""

    def __init__(self, c=8):
        super().__init__(c)
        self.enc0 = block(3, c)
        self.dec1 = block(4 * c, 2 * c)
        self.dec0 = nn.Sequential(nn.Conv2d(2 * c, c, 1, bias=False), nn.BatchNorm2d(c), nn.ReLU(inplace=True))


ARCHS = {"unet": UNet, "lite": UNetLite}


# ---------------------------------------------------------------------------------------------
# Metrics


def confusion(pred, truth):
    """pred 0/1, truth 0/1/255 (ignored): tp, fp, tn, fn over the valid pixels."""
    v = truth != 255
    p, t = pred[v].astype(bool), truth[v].astype(bool)
    return np.array([(p & t).sum(), (p & ~t).sum(), (~p & ~t).sum(), (~p & t).sum()], np.int64)


def scores(c):
    tp, fp, tn, fn = (float(v) for v in c)
    prec = tp / (tp + fp) if tp + fp else 0.0
    rec = tp / (tp + fn) if tp + fn else 0.0
    return {
        "f1": 2 * prec * rec / (prec + rec) if prec + rec else 0.0,
        "accuracy": (tp + tn) / max(tp + fp + tn + fn, 1.0),
        "recall": rec,
        "precision": prec,
        "specificity": tn / (tn + fp) if tn + fp else 0.0,
        "npv": tn / (tn + fn) if tn + fn else 0.0,
        "false_negative_rate_of_pixels": fn / max(tp + fp + tn + fn, 1.0),
        "pixels": int(tp + fp + tn + fn),
    }


def reduced_truth(f):
    """Ground truth at the working size: majority of each kxk block's valid pixels; a block with
    no valid pixel is ignored."""
    return np.where(f["vfrac"] > 0, (f["target"] >= 0.5).astype(np.uint8), 255).astype(np.uint8)


def evaluate(model, frames, colour):
    """Test metrics at the working size and, through the Rust path's quantise + bilinear
    enlargement + threshold, at full resolution; also the all-brick mask's F1 for reference."""
    model.eval()
    c_small = np.zeros(4, np.int64)
    c_full = np.zeros(4, np.int64)
    c_all = np.zeros(4, np.int64)
    per = {}
    with torch.no_grad():
        for f in frames:
            p = model(to_tensor(net_input(f["small"], colour)))[0, 0].numpy()
            p8 = prob_to_u8(p)
            cs = confusion((p8 >= 128).astype(np.uint8), reduced_truth(f))
            fh, fw = f["full_mask"].shape
            full8 = bilinear_u8(p8, fw, fh)
            cf = confusion((full8 >= 128).astype(np.uint8), f["full_mask"])
            ca = confusion(np.ones_like(f["full_mask"]), f["full_mask"])
            c_small += cs
            c_full += cf
            c_all += ca
            top = f["name"].split("/")[0]
            scen = top if "/" in f["name"] and not top[-1].isdigit() else top.rsplit("-", 1)[0]
            per.setdefault(scen, np.zeros(4, np.int64))
            per[scen] += cf
    model.train()
    return {
        "reduced": scores(c_small),
        "full_frame": scores(c_full),
        "all_brick_baseline_full": scores(c_all),
        "full_by_scenario": {k: {"f1": scores(v)["f1"], "accuracy": scores(v)["accuracy"]} for k, v in sorted(per.items())},
    }


# ---------------------------------------------------------------------------------------------


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--train", required=True, help="folder of exported training frames")
    ap.add_argument("--test", required=True, help="folder of exported test frames")
    ap.add_argument("--out", required=True, help="ONNX model to write")
    ap.add_argument("--log", required=True, help="JSON training log to write")
    ap.add_argument("--fixture", help="parity fixture folder (tests/fixtures) to write into")
    ap.add_argument("--epochs", type=int, default=40)
    ap.add_argument("--batch", type=int, default=4)
    ap.add_argument("--base", type=int, default=8, help="base channel count")
    ap.add_argument("--arch", choices=sorted(ARCHS), default="unet", help="network variant")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--threads", type=int, default=1, help="torch threads (1: see README)")
    ap.add_argument("--colour", choices=COLOURS, default="absolute", help="how the network sees colour")
    ap.add_argument("--brick-weight", type=float, default=BRICK_WEIGHT,
                    help="loss weight of brick pixels against mortar's 1.0 (the paper: 0.35)")
    ap.add_argument("--zoom", type=float, default=1.0, help="largest zoom of the zoom augmentation (1: none)")
    ap.add_argument("--wide-augment", action="store_true",
                    help="also recolour the walls and blur, noise and JPEG-compress them (`recolour`, `degrade`)")
    args = ap.parse_args()

    started = time.time()
    torch.manual_seed(args.seed)
    torch.set_num_threads(args.threads)
    rng = np.random.default_rng(args.seed)

    train = load_frames(args.train)
    test = load_frames(args.test)
    print(f"{len(train)} training frames, {len(test)} test frames", flush=True)

    model = ARCHS[args.arch](args.base)
    params = sum(p.numel() for p in model.parameters())
    opt = torch.optim.Adam(model.parameters(), lr=LR)
    sched = torch.optim.lr_scheduler.StepLR(opt, step_size=LR_STEP_EPOCHS, gamma=LR_GAMMA)
    epochs = []
    for epoch in range(args.epochs):
        t0 = time.time()
        order = rng.permutation(len(train))
        total, count = 0.0, 0
        for b in range(0, len(order), args.batch):
            xs, ts, ws = [], [], []
            for i in order[b : b + args.batch]:
                f = train[i]
                x = f["small"].astype(np.float32).transpose(2, 0, 1) / np.float32(255.0)
                x, t, w = augment(rng, x, f["target"], f["vfrac"], args.colour, args.zoom, args.wide_augment)
                xs.append(x)
                ts.append(t)
                ws.append(w)
            x = torch.from_numpy(np.stack(xs))
            t = torch.from_numpy(np.stack(ts))[:, None]
            # Brick pixels weigh --brick-weight, mortar 1.0 (soft targets interpolate), ignored
            # pixels 0.
            w = torch.from_numpy(np.stack(ws))[:, None] * (t * args.brick_weight + (1 - t))
            p = model(x).clamp(1e-6, 1 - 1e-6)
            loss = (nn.functional.binary_cross_entropy(p, t, reduction="none") * w).sum() / w.sum()
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += loss.item() * len(xs)
            count += len(xs)
        lr = opt.param_groups[0]["lr"]
        sched.step()
        m = evaluate(model, test, args.colour)
        rec = {
            "epoch": epoch + 1,
            "lr": lr,
            "train_loss": total / count,
            "test_f1_reduced": m["reduced"]["f1"],
            "test_accuracy_reduced": m["reduced"]["accuracy"],
            "test_f1_full": m["full_frame"]["f1"],
            "test_accuracy_full": m["full_frame"]["accuracy"],
            "seconds": time.time() - t0,
        }
        epochs.append(rec)
        print(json.dumps(rec), flush=True)

    final = evaluate(model, test, args.colour)
    train_secs = time.time() - started

    # Export: opset 13, the TorchScript exporter (no onnxscript needed), H and W free so the
    # Rust side runs it at the working size of any frame or photo; the colour it expects goes
    # into the metadata.
    model.eval()
    dummy = torch.zeros(1, 3, NET_H, NET_W)
    torch.onnx.export(
        model, (dummy,), args.out, dynamo=False, opset_version=OPSET,
        input_names=["rgb"], output_names=["brick_probability"], do_constant_folding=True,
        dynamic_axes={"rgb": {2: "height", 3: "width"}, "brick_probability": {2: "height", 3: "width"}},
    )
    exported = onnx.load(args.out)
    meta = exported.metadata_props.add()
    meta.key, meta.value = "colour_input", args.colour
    onnx.checker.check_model(exported)
    onnx.save(exported, args.out)
    sess_opts = ort.SessionOptions()
    sess_opts.intra_op_num_threads = 1
    sess = ort.InferenceSession(args.out, sess_opts, providers=["CPUExecutionProvider"])

    # Parity fixture: two fixed inputs (a test frame at the working size, as u8 HWC, and seeded
    # noise), each run through onnxruntime; PyTorch must agree with it first.
    parity = {}
    if args.fixture:
        fx = Path(args.fixture)
        fx.mkdir(parents=True, exist_ok=True)
        noise = np.random.default_rng(12345).integers(0, 256, (NET_H, NET_W, 3), dtype=np.uint8)
        first = next(f for f in test if f["small"].shape[:2] == (NET_H, NET_W))
        raw = np.stack([first["small"], noise])  # 2 x H x W x 3 u8, as shrunk from the frame
        inputs = np.stack([net_input(u8, args.colour) for u8 in raw])  # the network's input
        outs = []
        for u8 in inputs:
            x = to_tensor(u8)
            o = sess.run(None, {"rgb": x.numpy()})[0]
            with torch.no_grad():
                pt = model(x).numpy()
            parity.setdefault("torch_vs_onnxruntime_max_abs", 0.0)
            parity["torch_vs_onnxruntime_max_abs"] = max(parity["torch_vs_onnxruntime_max_abs"], float(np.abs(o - pt).max()))
            outs.append(o[0, 0])
        np.save(fx / "unet-parity-input.npy", inputs)
        np.save(fx / "unet-parity-output.npy", np.stack(outs).astype(np.float32))
        # The normaliser in numpy against the Rust one (tests/unet.rs): raw working-size images
        # and what `normalise_u8` makes of them.
        np.save(fx / "unet-normalise-input.npy", raw)
        np.save(fx / "unet-normalise-output.npy", np.stack([normalise_u8(u8) for u8 in raw]))
        parity["inputs"] = [first["name"], "uniform noise, numpy default_rng(12345)"]
        parity["colour"] = args.colour
        # A model the loader must refuse: a 4-channel (RGB-D) input, one convolution.
        wrong = nn.Sequential(nn.Conv2d(4, 1, 1), nn.Sigmoid()).eval()
        torch.onnx.export(
            wrong, (torch.zeros(1, 4, NET_H, NET_W),), str(fx / "unet-wrong-input.onnx"),
            dynamo=False, opset_version=OPSET, input_names=["rgbd"], output_names=["brick_probability"],
        )
        print(f"parity fixture written, torch vs onnxruntime max |diff| {parity['torch_vs_onnxruntime_max_abs']:.2e}")

    # onnxruntime speed at the working size, one thread (for the record next to tract's).
    x = to_tensor(net_input(first["small"] if args.fixture else test[0]["small"], args.colour)).numpy()
    times = []
    for _ in range(20):
        t0 = time.perf_counter()
        sess.run(None, {"rgb": x})
        times.append(time.perf_counter() - t0)

    log = {
        "command": " ".join([os.path.basename(sys.executable)] + sys.argv),
        "seed": args.seed,
        "epochs": args.epochs,
        "batch": args.batch,
        "base_channels": args.base,
        "arch": args.arch,
        "parameters": params,
        "optimizer": "Adam",
        "lr": LR, "lr_step_epochs": LR_STEP_EPOCHS, "lr_gamma": LR_GAMMA,
        "brick_loss_weight": args.brick_weight,
        "max_zoom": args.zoom,
        "wide_augment": args.wide_augment,
        "colour": args.colour,
        "input": {"name": "rgb", "shape": [1, 3, "height", "width"], "d435_frame": [1, 3, NET_H, NET_W], "colour": args.colour, "scale": "RGB8 (frame-normalised for frame_normalised) / 255, NCHW, shrunk from the frame with tiles.rs resize_bilinear to free_working_size"},
        "output": {"name": "brick_probability", "shape": [1, 1, "height", "width"]},
        "opset": OPSET,
        "train_frames": [f["name"] for f in train],
        "test_frames": [f["name"] for f in test],
        "threads": args.threads,
        "training_wall_seconds": train_secs,
        "final_test": final,
        "onnxruntime_1thread_median_ms": 1000 * float(np.median(times)),
        "parity": parity,
        "versions": {"python": platform.python_version(), "torch": torch.__version__, "onnx": onnx.__version__, "onnxruntime": ort.__version__, "numpy": np.__version__},
        "per_epoch": epochs,
    }
    with open(args.log, "w") as fh:
        json.dump(log, fh, indent=1)
        fh.write("\n")
    print(json.dumps(final, indent=1))
    print(f"wrote {args.out} ({os.path.getsize(args.out)} bytes) and {args.log}; trained in {train_secs:.0f} s")


if __name__ == "__main__":
    main()
