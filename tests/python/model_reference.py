"""PyTorch reference of aranet's networks, for the Burn parity test (tests/model_parity.rs).

Each class re-implements one Burn module of crates/models/src/ with the same parameter names, so the
state dict it saves is what `aranet import` reads:

- `Generator`: PF-Net's `_netG` (official layout of model_PFNet.py) and ARaNet (the same module
  with channel attention, decoder BN and residual refinement switched on), for the presets of
  `GeneratorConfig::{pfnet, aranet_full, aranet_compact}`;
- `Pcn`: PCN without BN, with the PyTorch ports' `nn.Sequential` names (`first_conv`, ...).

    model_reference.py ARCH OUT_DIR [--batch B] [--seed S] [--output-mode missing_region|complete]
                       [--variants]

writes into OUT_DIR: `weights.pt` (torch.save of the state dict), `weights.safetensors`, the
inputs and every output level as raw little-endian f32 (`*.f32`), and `reference.json` naming
each file with its shape. Weights are seeded random, and every BatchNorm gets running
statistics of its own (the batch statistics of a calibration pass, then perturbed), so
inference-mode BN is exercised. `--variants` also writes broken and wrapped state dicts for
the importer's error tests: `missing.pt` (one tensor removed), `wrong_shape.pt` (one tensor
with another shape), `dataparallel.pt` (DataParallel's `module.` prefix inside a
`{"epoch", "state_dict"}` checkpoint, as PF-Net's Train_PFNet.py saves it).
"""

import argparse
import json
import os
import sys

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

# ---------------------------------------------------------------------------------------------
# Configurations: GeneratorConfig::{pfnet, aranet_full, aranet_compact} and PcnConfig::new()
# ---------------------------------------------------------------------------------------------

PFNET = dict(
    point_scales=[2048, 1024, 512],
    encoder_channels=[64, 64, 128, 256, 512, 1024],
    attention_reduction=None,
    trunk_channels=[1024, 512, 256],
    medium_channels=128,
    fine_channels=[512, 256],
    decoder_bn=False,
    refinement_channels=None,
    coarse_points=64,
    medium_points=128,
)
ARANET_FULL = dict(PFNET, attention_reduction=2, decoder_bn=True, refinement_channels=[64, 128])
ARANET_COMPACT = dict(
    ARANET_FULL,
    encoder_channels=[32, 32, 64, 128, 256, 512],
    trunk_channels=[512, 256, 128],
    medium_channels=64,
    fine_channels=[128, 64],
    refinement_channels=[32, 64],
)
GENERATORS = {"pfnet": PFNET, "aranet-full": ARANET_FULL, "aranet-compact": ARANET_COMPACT}
FINE_POINTS = {"missing_region": 512, "complete": 2048}
PCN = dict(
    first_channels=[128, 256],
    second_channels=[512, 1024],
    mlp_channels=[1024, 1024],
    folding_channels=[512, 512],
    num_coarse=1024,
    grid_size=4,
    grid_scale=0.05,
    input_points=2048,
)


# ---------------------------------------------------------------------------------------------
# Generator (layers.rs, generator.rs)
# ---------------------------------------------------------------------------------------------


class ChannelAttention(nn.Module):
    """x · σ(MLP(avgpool x) + MLP(maxpool x)), MLP C → C/r → C with biases."""

    def __init__(self, channels, reduction):
        super().__init__()
        hidden = max(channels // max(reduction, 1), 1)
        self.fc1 = nn.Linear(channels, hidden)
        self.fc2 = nn.Linear(hidden, channels)

    def forward(self, x):  # (B, C, N, 1)
        b, c = x.shape[:2]
        avg = x.mean(dim=2).reshape(b, c)
        mx = x.amax(dim=2).reshape(b, c)

        def mlp(v):
            return self.fc2(F.relu(self.fc1(v)))

        return x * torch.sigmoid(mlp(avg) + mlp(mx)).reshape(b, c, 1, 1)


class Convlayer(nn.Module):
    """One scale's encoder: Conv2d(1, C1, (1, 3)), five 1×1 convs, BN + ReLU each."""

    def __init__(self, cfg):
        super().__init__()
        c = cfg["encoder_channels"]
        self.conv1 = nn.Conv2d(1, c[0], (1, 3))
        self.conv2 = nn.Conv2d(c[0], c[1], 1)
        self.conv3 = nn.Conv2d(c[1], c[2], 1)
        self.conv4 = nn.Conv2d(c[2], c[3], 1)
        self.conv5 = nn.Conv2d(c[3], c[4], 1)
        self.conv6 = nn.Conv2d(c[4], c[5], 1)
        for i in range(6):
            setattr(self, f"bn{i + 1}", nn.BatchNorm2d(c[i]))
        r = cfg["attention_reduction"]
        for i in range(3, 7):
            setattr(self, f"ca{i}", ChannelAttention(c[i - 1], r) if r else None)

    def forward(self, x):  # (B, N, 3)
        def attend(ca, y):
            return ca(y) if ca is not None else y

        x = F.relu(self.bn1(self.conv1(x.unsqueeze(1))))
        x = F.relu(self.bn2(self.conv2(x)))
        x3 = attend(self.ca3, F.relu(self.bn3(self.conv3(x))))
        x4 = attend(self.ca4, F.relu(self.bn4(self.conv4(x3))))
        x5 = attend(self.ca5, F.relu(self.bn5(self.conv5(x4))))
        x6 = attend(self.ca6, F.relu(self.bn6(self.conv6(x5))))
        pooled = [y.amax(dim=2).flatten(1) for y in (x6, x5, x4, x3)]
        return torch.cat(pooled, 1)


class Latentfeature(nn.Module):
    """Three scale encoders (ModuleLists of one, as PF-Net), fused by Conv1d(3, 1, 1) + BN."""

    def __init__(self, cfg):
        super().__init__()
        self.Convlayers1 = nn.ModuleList([Convlayer(cfg)])
        self.Convlayers2 = nn.ModuleList([Convlayer(cfg)])
        self.Convlayers3 = nn.ModuleList([Convlayer(cfg)])
        self.conv1 = nn.Conv1d(3, 1, 1)
        self.bn1 = nn.BatchNorm1d(1)

    def forward(self, scales):
        outs = [
            self.Convlayers1[0](scales[0]),
            self.Convlayers2[0](scales[1]),
            self.Convlayers3[0](scales[2]),
        ]
        stacked = torch.stack(outs, 1)  # (B, 3, L)
        return F.relu(self.bn1(self.conv1(stacked))).flatten(1)


class Refinement(nn.Module):
    """ARaNet's residual refinement: ConvT 3 → H1, BN, 1×1 H1 → H2, BN, 1×1 H2 → 3; P + ΔP."""

    def __init__(self, h1, h2):
        super().__init__()
        self.deconv = nn.ConvTranspose1d(3, h1, 1)
        self.bn1 = nn.BatchNorm1d(h1)
        self.conv1 = nn.Conv1d(h1, h2, 1)
        self.bn2 = nn.BatchNorm1d(h2)
        self.conv2 = nn.Conv1d(h2, 3, 1)

    def forward(self, points):  # (B, P, 3)
        x = points.transpose(1, 2)
        x = F.relu(self.bn1(self.deconv(x)))
        x = F.relu(self.bn2(self.conv1(x)))
        return points + self.conv2(x).transpose(1, 2)


def grow(centres, offsets):
    """(B, P, 3) centres + (B, 3k, P) offsets → (B, P·k, 3), PF-Net's expand-and-add."""
    b, p, _ = centres.shape
    k = offsets.shape[1] // 3
    grown = offsets.transpose(1, 2).reshape(b, p, k, 3) + centres.unsqueeze(2)
    return grown.reshape(b, p * k, 3)


class Generator(nn.Module):
    """PF-Net's `_netG` with ARaNet's switches."""

    def __init__(self, cfg, fine_points):
        super().__init__()
        latent = sum(cfg["encoder_channels"][2:])
        t1, t2, t3 = cfg["trunk_channels"]
        f1, f2 = cfg["fine_channels"]
        nc, nm = cfg["coarse_points"], cfg["medium_points"]
        self.latentfeature = Latentfeature(cfg)
        self.fc1 = nn.Linear(latent, t1)
        self.fc2 = nn.Linear(t1, t2)
        self.fc3 = nn.Linear(t2, t3)
        self.fc1_1 = nn.Linear(t1, f1 * nm)
        self.fc2_1 = nn.Linear(t2, cfg["medium_channels"] * nc)
        self.fc3_1 = nn.Linear(t3, nc * 3)
        self.conv1_1 = nn.Conv1d(f1, f1, 1)
        self.conv1_2 = nn.Conv1d(f1, f2, 1)
        self.conv1_3 = nn.Conv1d(f2, 3 * fine_points // nm, 1)
        self.conv2_1 = nn.Conv1d(cfg["medium_channels"], 3 * nm // nc, 1)
        bn = cfg["decoder_bn"]
        for name, c in [("bn1", t1), ("bn2", t2), ("bn3", t3), ("bn1_", f1), ("bn2_", f2)]:
            setattr(self, name, nn.BatchNorm1d(c) if bn else None)
        rc = cfg["refinement_channels"]
        self.refine = Refinement(rc[0], rc[1]) if rc else None

    @staticmethod
    def _bn_relu(bn, x):
        return F.relu(bn(x) if bn is not None else x)

    def forward(self, scales):
        latent = self.latentfeature(scales)
        x1 = self._bn_relu(self.bn1, self.fc1(latent))
        x2 = self._bn_relu(self.bn2, self.fc2(x1))
        x3 = self._bn_relu(self.bn3, self.fc3(x2))
        b = x3.shape[0]

        coarse_flat = self.fc3_1(x3)
        nc = coarse_flat.shape[1] // 3
        coarse = coarse_flat.reshape(b, nc, 3)

        medium_feat = F.relu(self.fc2_1(x2))
        medium = grow(coarse, self.conv2_1(medium_feat.reshape(b, -1, nc)))
        nm = medium.shape[1]

        fine_feat = F.relu(self.fc1_1(x1)).reshape(b, -1, nm)
        fine_feat = self._bn_relu(self.bn1_, self.conv1_1(fine_feat))
        fine_feat = self._bn_relu(self.bn2_, self.conv1_2(fine_feat))
        fine_offsets = self.conv1_3(fine_feat)

        out = {"coarse": coarse, "medium": medium}
        if self.refine is not None:
            refined = self.refine(torch.cat([coarse, medium], 1))
            out["refined"] = refined
            centres = refined[:, nc : nc + nm]
        else:
            centres = medium
        out["fine"] = grow(centres, fine_offsets)
        return out


# ---------------------------------------------------------------------------------------------
# PCN (pcn.rs)
# ---------------------------------------------------------------------------------------------


def sequential(layers):
    """Layers with a ReLU between consecutive ones, as the PCN ports' nn.Sequential."""
    mods = []
    for i, layer in enumerate(layers):
        mods.append(layer)
        if i + 1 < len(layers):
            mods.append(nn.ReLU())
    return nn.Sequential(*mods)


def conv_stack(c_in, widths):
    ins = [c_in] + widths[:-1]
    return sequential([nn.Conv1d(i, o, 1) for i, o in zip(ins, widths)])


class Pcn(nn.Module):
    """PCN: PointNet encoder, FC coarse decoder, folding decoder (no BN)."""

    def __init__(self, cfg):
        super().__init__()
        first, second = cfg["first_channels"], cfg["second_channels"]
        latent = second[-1]
        self.first_conv = conv_stack(3, first)
        self.second_conv = conv_stack(2 * first[1], second)
        widths = cfg["mlp_channels"] + [cfg["num_coarse"] * 3]
        ins = [latent] + widths[:-1]
        self.mlp = sequential([nn.Linear(i, o) for i, o in zip(ins, widths)])
        self.final_conv = conv_stack(latent + 5, cfg["folding_channels"] + [3])
        self.grid_size = cfg["grid_size"]
        self.grid_scale = cfg["grid_scale"]

    def forward(self, points):  # (B, N, 3)
        b = points.shape[0]
        f = self.first_conv(points.transpose(1, 2))
        g = f.amax(dim=2, keepdim=True).expand_as(f)
        f = self.second_conv(torch.cat([f, g], 1))
        latent = f.amax(dim=2, keepdim=True)  # (B, L, 1)
        coarse = self.mlp(latent.transpose(1, 2)).reshape(b, -1, 3)
        nc = coarse.shape[1]

        s = self.grid_size
        g2 = s * s
        lin = torch.tensor(
            [-self.grid_scale + 2.0 * self.grid_scale * (i / (s - 1) if s > 1 else 0.5)
             for i in range(s)],
            dtype=torch.float32,
        )
        k = torch.arange(g2)
        grid = torch.stack([lin[k % s], lin[k // s]])  # (2, g2): point r·s + c is (lin[c], lin[r])
        grid = grid.repeat(1, nc).unsqueeze(0).expand(b, 2, nc * g2)
        centres = coarse.unsqueeze(2).expand(b, nc, g2, 3).reshape(b, nc * g2, 3)
        feat = torch.cat(
            [grid, centres.transpose(1, 2), latent.expand(b, latent.shape[1], nc * g2)], 1
        )
        offsets = self.final_conv(feat)
        return {"coarse": coarse, "fine": centres + offsets.transpose(1, 2)}


# ---------------------------------------------------------------------------------------------
# Fixtures
# ---------------------------------------------------------------------------------------------


def build(arch, output_mode):
    if arch == "pcn":
        return Pcn(PCN), [PCN["input_points"]]
    cfg = GENERATORS[arch]
    return Generator(cfg, FINE_POINTS[output_mode]), cfg["point_scales"]


def normalised_cloud(gen, n):
    """A cloud on a wobbly unit sphere, centred, scaled into the unit ball."""
    v = torch.randn(n, 3, generator=gen)
    v = v / v.norm(dim=1, keepdim=True)
    r = 1.0 + 0.15 * torch.sin(3.0 * v[:, :1]) * torch.cos(2.0 * v[:, 1:2])
    p = v * r * torch.tensor([1.0, 0.7, 0.45])
    p = p - p.mean(0)
    return p / p.norm(dim=1).max()


def inputs(gen, batch, scales):
    """Per scale a (B, N, 3) tensor; coarser scales are random subsets of the finest."""
    clouds = [normalised_cloud(gen, scales[0]) for _ in range(batch)]
    out = []
    for n in scales:
        out.append(torch.stack([c[torch.randperm(scales[0], generator=gen)[:n]] for c in clouds]))
    return out


def run(model, xs):
    """Forward on the input scales (PCN reads the finest only)."""
    return model(xs[0]) if isinstance(model, Pcn) else model(xs)


def set_bn_statistics(model, scales, gen):
    """Running statistics of a calibration batch, then perturbed, for every BatchNorm."""
    bns = [m for m in model.modules() if isinstance(m, nn.modules.batchnorm._BatchNorm)]
    for m in bns:
        m.reset_running_stats()
        m.momentum = None  # cumulative average: one pass gives the batch statistics
    if bns:
        model.train()
        with torch.no_grad():
            run(model, inputs(gen, 8, scales))
        with torch.no_grad():
            for m in bns:
                c = m.num_features
                # A few calibration clouds leave some channels with a tiny variance, which
                # would blow activations up on other clouds: floor it at half the mean.
                var = m.running_var + 0.5 * m.running_var.mean()
                m.running_mean += 0.1 * torch.randn(c, generator=gen) * var.sqrt()
                m.running_var.copy_(var * (0.5 + torch.rand(c, generator=gen)))
                m.weight.copy_(0.75 + 0.5 * torch.rand(c, generator=gen))
                m.bias.copy_(0.1 * torch.randn(c, generator=gen))
    model.eval()


def write_f32(path, t):
    t.detach().to(torch.float32).contiguous().numpy().astype("<f4").tofile(path)


def chamfer(pred, gt):
    """PF-Net's symmetric squared Chamfer, ½(mean_P min_G ‖p−g‖² + mean_G min_P ‖g−p‖²) averaged
    over the batch, from ‖a‖² + ‖b‖² − 2a·b clamped at 0 (crates/train/src/loss.rs)."""
    d = (
        (pred * pred).sum(2, keepdim=True)
        + (gt * gt).sum(2).unsqueeze(1)
        - 2.0 * pred.bmm(gt.transpose(1, 2))
    ).clamp_min(0.0)
    return 0.5 * (d.min(2).values.mean() + d.min(1).values.mean())


def training_loss(out, targets, alphas=(0.01, 0.02)):
    """`aranet train --no-adversarial`'s generator loss: 100 · (CD_fine + α₁ CD_coarse + α₂
    CD_medium), α of PF-Net's first stage."""
    return 100.0 * (
        chamfer(out["fine"], targets["fine"])
        + alphas[0] * chamfer(out["coarse"], targets["coarse"])
        + alphas[1] * chamfer(out["medium"], targets["medium"])
    )


def training_targets(gen, batch, fine_points):
    """Missing-region targets: a (B, fine, 3) cloud, its first 64 and 128 points as the coarse
    and medium targets (timing and gradients do not need FPS here)."""
    fine = inputs(gen, batch, [fine_points])[0]
    return {"fine": fine, "coarse": fine[:, :64].contiguous(),
            "medium": fine[:, :128].contiguous()}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("arch", choices=sorted(GENERATORS) + ["pcn"])
    ap.add_argument("out")
    ap.add_argument("--batch", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--output-mode", choices=sorted(FINE_POINTS), default="missing_region")
    ap.add_argument("--variants", action="store_true")
    ap.add_argument("--grads", action="store_true",
                    help="also the training loss and train-mode parameter gradients (generators)")
    args = ap.parse_args()

    torch.manual_seed(args.seed)
    torch.set_num_threads(max(1, min(2, os.cpu_count() or 1)))
    gen = torch.Generator().manual_seed(args.seed + 1)
    model, scales = build(args.arch, args.output_mode)
    set_bn_statistics(model, scales, gen)

    os.makedirs(args.out, exist_ok=True)
    state = model.state_dict()
    torch.save(state, os.path.join(args.out, "weights.pt"))
    files = {"pytorch": "weights.pt"}
    try:
        from safetensors.torch import save_file
    except ImportError:
        print("model_reference: safetensors not installed; no .safetensors", file=sys.stderr)
    else:
        save_file({k: v.contiguous() for k, v in state.items()},
                  os.path.join(args.out, "weights.safetensors"))
        files["safetensors"] = "weights.safetensors"

    xs = inputs(gen, args.batch, scales)
    with torch.inference_mode():
        ys = run(model, xs)
    meta = {
        "arch": args.arch,
        "output_mode": args.output_mode,
        "batch": args.batch,
        "seed": args.seed,
        "torch": torch.__version__,
        "weights": files,
        "parameters": sum(p.numel() for p in model.parameters()),
        "inputs": [],
        "outputs": {},
    }
    for i, x in enumerate(xs):
        name = f"input{i}.f32"
        write_f32(os.path.join(args.out, name), x)
        meta["inputs"].append({"file": name, "shape": list(x.shape)})
    for level, y in ys.items():
        name = f"{level}.f32"
        write_f32(os.path.join(args.out, name), y)
        meta["outputs"][level] = {"file": name, "shape": list(y.shape)}

    if args.grads:
        # Train mode: the training loss's value, and the gradients of a smooth probe of the
        # three levels, Σ mean(level · R) with fixed Gaussian R (the Chamfer's nearest-point
        # choices flip under f32 rounding, so its gradients are no fixed-tolerance reference).
        model.train()
        targets = training_targets(gen, args.batch, FINE_POINTS[args.output_mode])
        out = run(model, xs)
        meta["loss"] = training_loss(out, targets).item()
        probes = {level: torch.randn(out[level].shape, generator=gen)
                  for level in ("coarse", "medium", "fine")}
        sum((out[level] * r).mean() for level, r in probes.items()).backward()
        meta["targets"] = {}
        meta["probes"] = {}
        for kind, tensors in (("targets", targets), ("probes", probes)):
            for level, t in tensors.items():
                name = f"{kind}_{level}.f32"
                write_f32(os.path.join(args.out, name), t)
                meta[kind][level] = {"file": name, "shape": list(t.shape)}
        meta["grads"] = {}
        for i, (key, p) in enumerate(model.named_parameters()):
            name = f"grad{i}.f32"
            write_f32(os.path.join(args.out, name), p.grad)
            meta["grads"][key] = {"file": name, "shape": list(p.grad.shape)}

    if args.variants:
        keys = [k for k in state if not k.endswith("num_batches_tracked")]
        dropped = keys[len(keys) // 2]
        torch.save({k: v for k, v in state.items() if k != dropped},
                   os.path.join(args.out, "missing.pt"))
        reshaped = next(k for k in keys if k.endswith(".weight") and state[k].dim() == 2)
        bad = dict(state)
        w = state[reshaped]
        bad[reshaped] = torch.zeros(w.shape[0], w.shape[1] + 1)
        torch.save(bad, os.path.join(args.out, "wrong_shape.pt"))
        torch.save({"epoch": 3, "state_dict": {"module." + k: v for k, v in state.items()}},
                   os.path.join(args.out, "dataparallel.pt"))
        meta["variants"] = {
            "missing": {"file": "missing.pt", "tensor": dropped},
            "wrong_shape": {"file": "wrong_shape.pt", "tensor": reshaped,
                            "shape": list(bad[reshaped].shape)},
            "dataparallel": {"file": "dataparallel.pt"},
        }

    with open(os.path.join(args.out, "reference.json"), "w") as f:
        json.dump(meta, f, indent=1)


if __name__ == "__main__":
    main()
