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

Input data: folders written by `brickseg capture export` (`<stem>_color.png` RGB8 and
`<stem>_mask.png` grey: 255 brick, 0 mortar, 128 ignore; src/capture/images.rs).

Outputs: the ONNX model (opset 13, fixed input 1x3x120x212, float32 RGB / 255, NCHW; output
1x1x120x212 sigmoid probability), a JSON training log with per-epoch loss and test metrics, and
a parity fixture (inputs plus onnxruntime's outputs) for tests/unet.rs.
"""

import argparse
import glob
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
from PIL import Image

# D435 colour stream size used by brickseg (paper: streams at 848x480).
FULL_W, FULL_H = 848, 480
# Working size: a quarter on each side. Divisible by 4 for the network's two 2x2 poolings.
NET_W, NET_H = 212, 120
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


def prob_to_u8(p):
    """Network probability (0..1) to the u8 plane the Rust side upsamples (src/unet `quantise`)."""
    return to_u8(p.astype(np.float32) * np.float32(255.0))


# ---------------------------------------------------------------------------------------------
# Data


def load_frames(root):
    """Every `<stem>_color.png` with its `<stem>_mask.png` under `root`, sorted by path."""
    frames = []
    for color in sorted(Path(p) for p in glob.glob(os.path.join(root, "**", "*_color.png"), recursive=True)):
        mask_path = color.with_name(color.name.replace("_color.png", "_mask.png"))
        if not mask_path.exists():
            sys.exit(f"{mask_path}: missing (every training frame needs its ground truth)")
        rgb = np.array(Image.open(color).convert("RGB"))
        png = np.array(Image.open(mask_path))
        if rgb.shape != (FULL_H, FULL_W, 3) or png.shape != (FULL_H, FULL_W):
            sys.exit(f"{color}: {rgb.shape} / mask {png.shape}, expected {FULL_H}x{FULL_W}")
        bad = ~np.isin(png, (PNG_BRICK, PNG_MORTAR, PNG_IGNORE))
        if bad.any():
            sys.exit(f"{mask_path}: grey levels other than 0, 128, 255")
        small = bilinear_u8(rgb, NET_W, NET_H)
        valid = png != PNG_IGNORE
        brick = png == PNG_BRICK
        # Per 4x4 block of the full frame: the brick fraction among valid pixels (a soft target)
        # and the valid fraction (the pixel's weight), so the reduced-resolution loss sees the
        # mortar joints' true width instead of an aliased nearest-neighbour sample.
        blk = lambda a: a.reshape(NET_H, FULL_H // NET_H, NET_W, FULL_W // NET_W).mean(axis=(1, 3))
        vfrac = blk(valid.astype(np.float32))
        bfrac = blk((brick & valid).astype(np.float32))
        target = np.where(vfrac > 0, bfrac / np.maximum(vfrac, 1e-6), 0.0).astype(np.float32)
        frames.append(
            {
                "name": os.path.relpath(str(color).replace("_color.png", ""), root),
                "small": small,
                "target": target,
                "vfrac": vfrac,
                "full_mask": np.where(valid, brick.astype(np.uint8), 255).astype(np.uint8),
            }
        )
    if not frames:
        sys.exit(f"{root}: no *_color.png found")
    return frames


def to_tensor(small_u8):
    """HxWx3 u8 to 1x3xHxW float32 in 0..1: the network's input (src/unet `fill_input`)."""
    return torch.from_numpy(small_u8.astype(np.float32).transpose(2, 0, 1)[None] / np.float32(255.0))


def augment(rng, x, t, w):
    """The paper's augmentations: flips, contrast and brightness changes (x: 3xHxW in 0..1)."""
    if rng.random() < 0.5:
        x, t, w = x[:, :, ::-1], t[:, ::-1], w[:, ::-1]
    if rng.random() < 0.5:
        x, t, w = x[:, ::-1, :], t[::-1, :], w[::-1, :]
    contrast = rng.uniform(0.7, 1.3)
    brightness = rng.uniform(-0.15, 0.15)
    mean = x.mean()
    x = np.clip((x - mean) * contrast + mean + brightness, 0.0, 1.0)
    # Quantise like a u8 frame would be.
    x = np.round(x * 255.0) / 255.0
    return x.astype(np.float32), np.ascontiguousarray(t), np.ascontiguousarray(w)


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
    """Ground truth at the working size: majority of each 4x4 block's valid pixels; a block with
    no valid pixel is ignored."""
    return np.where(f["vfrac"] > 0, (f["target"] >= 0.5).astype(np.uint8), 255).astype(np.uint8)


def evaluate(model, frames):
    """Test metrics at the working size and, through the Rust path's quantise + bilinear
    enlargement + threshold, at full resolution; also the all-brick mask's F1 for reference."""
    model.eval()
    c_small = np.zeros(4, np.int64)
    c_full = np.zeros(4, np.int64)
    c_all = np.zeros(4, np.int64)
    per = {}
    with torch.no_grad():
        for f in frames:
            p = model(to_tensor(f["small"]))[0, 0].numpy()
            p8 = prob_to_u8(p)
            cs = confusion((p8 >= 128).astype(np.uint8), reduced_truth(f))
            full8 = bilinear_u8(p8, FULL_W, FULL_H)
            cf = confusion((full8 >= 128).astype(np.uint8), f["full_mask"])
            ca = confusion(np.ones_like(f["full_mask"]), f["full_mask"])
            c_small += cs
            c_full += cf
            c_all += ca
            scen = f["name"].split("/")[0].rsplit("-", 1)[0]
            per.setdefault(scen, np.zeros(4, np.int64))
            per[scen] += cf
    model.train()
    return {
        "reduced_212x120": scores(c_small),
        "full_848x480": scores(c_full),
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
                x, t, w = augment(rng, x, f["target"], f["vfrac"])
                xs.append(x)
                ts.append(t)
                ws.append(w)
            x = torch.from_numpy(np.stack(xs))
            t = torch.from_numpy(np.stack(ts))[:, None]
            # Brick pixels weigh 0.35, mortar 1.0 (soft targets interpolate), ignored pixels 0.
            w = torch.from_numpy(np.stack(ws))[:, None] * (t * BRICK_WEIGHT + (1 - t))
            p = model(x).clamp(1e-6, 1 - 1e-6)
            loss = (nn.functional.binary_cross_entropy(p, t, reduction="none") * w).sum() / w.sum()
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += loss.item() * len(xs)
            count += len(xs)
        lr = opt.param_groups[0]["lr"]
        sched.step()
        m = evaluate(model, test)
        rec = {
            "epoch": epoch + 1,
            "lr": lr,
            "train_loss": total / count,
            "test_f1_reduced": m["reduced_212x120"]["f1"],
            "test_accuracy_reduced": m["reduced_212x120"]["accuracy"],
            "test_f1_full": m["full_848x480"]["f1"],
            "test_accuracy_full": m["full_848x480"]["accuracy"],
            "seconds": time.time() - t0,
        }
        epochs.append(rec)
        print(json.dumps(rec), flush=True)

    final = evaluate(model, test)
    train_secs = time.time() - started

    # Export: fixed shape, opset 13, the TorchScript exporter (no onnxscript needed).
    model.eval()
    dummy = torch.zeros(1, 3, NET_H, NET_W)
    torch.onnx.export(
        model, (dummy,), args.out, dynamo=False, opset_version=OPSET,
        input_names=["rgb"], output_names=["brick_probability"], do_constant_folding=True,
    )
    onnx.checker.check_model(onnx.load(args.out))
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
        inputs = np.stack([test[0]["small"], noise])  # 2 x H x W x 3 u8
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
        parity["inputs"] = [test[0]["name"], "uniform noise, numpy default_rng(12345)"]
        # A model the loader must refuse: a 4-channel (RGB-D) input, one convolution.
        wrong = nn.Sequential(nn.Conv2d(4, 1, 1), nn.Sigmoid()).eval()
        torch.onnx.export(
            wrong, (torch.zeros(1, 4, NET_H, NET_W),), str(fx / "unet-wrong-input.onnx"),
            dynamo=False, opset_version=OPSET, input_names=["rgbd"], output_names=["brick_probability"],
        )
        print(f"parity fixture written, torch vs onnxruntime max |diff| {parity['torch_vs_onnxruntime_max_abs']:.2e}")

    # onnxruntime speed at the working size, one thread (for the record next to tract's).
    x = to_tensor(test[0]["small"]).numpy()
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
        "brick_loss_weight": BRICK_WEIGHT,
        "input": {"name": "rgb", "shape": [1, 3, NET_H, NET_W], "scale": "RGB8 / 255, NCHW, shrunk from 848x480 with tiles.rs resize_bilinear"},
        "output": {"name": "brick_probability", "shape": [1, 1, NET_H, NET_W]},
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
