#!/usr/bin/env python3
"""PyTorch peer of `aviary bench train`: the same ResNet8, U-Net, LingUNet and PVN2 Stage 1, the
same protocol.

A measuring tool, not part of aviary or its tests. Install PyTorch on the machine first:

    python3 -m venv /tmp/torchenv && /tmp/torchenv/bin/pip install torch
    /tmp/torchenv/bin/python bench/pytorch_peer.py --json

(On PyPI `torch` brings CUDA libraries, ~5 GB; it runs on the CPU. Where the PyTorch CPU index
is reachable, `pip install torch --index-url https://download.pytorch.org/whl/cpu` is smaller.)

Protocol (same as aviary): float32, the process's thread count as set by the environment
(aviary uses all cores; so does this script unless OMP_NUM_THREADS says otherwise), Adam
(lr 1e-3), random inputs and targets drawn once, 3 warm-up steps, then timed steps of
forward + loss + backward + optimizer step for at least `--seconds` seconds. Inference latency
is one image through the network in eval mode, no gradients.
"""

import argparse
import json
import time

import torch
import torch.nn as nn
import torch.nn.functional as F


class ResBlock(nn.Module):
    """C(R(B(C(R(B(x)))))) + C1x1(x), stride 2 (DroNet's block)."""

    def __init__(self, cin, cout):
        super().__init__()
        self.bn1 = nn.BatchNorm2d(cin)
        self.conv1 = nn.Conv2d(cin, cout, 3, stride=2, padding=1)
        self.bn2 = nn.BatchNorm2d(cout)
        self.conv2 = nn.Conv2d(cout, cout, 3, padding=1)
        self.shortcut = nn.Conv2d(cin, cout, 1, stride=2)

    def forward(self, x):
        y = self.conv1(F.relu(self.bn1(x)))
        y = self.conv2(F.relu(self.bn2(y)))
        return y + self.shortcut(x)


class ResNet8(nn.Module):
    def __init__(self, height=64, width=64, channels=(32, 48, 72), hidden=256, logits=1800, cin=4):
        super().__init__()
        c0, c1, c2 = channels
        self.stem = nn.Conv2d(cin, c0, 5, stride=2, padding=2)
        self.pool = nn.MaxPool2d(3, stride=2, padding=1)
        self.block1 = ResBlock(c0, c1)
        self.block2 = ResBlock(c1, c2)
        self.fc = nn.Linear(c2 * (height // 16) * (width // 16), hidden)
        self.head = nn.Linear(hidden, logits)

    def forward(self, x):
        x = self.pool(self.stem(x))
        x = self.block2(self.block1(x))
        x = torch.flatten(F.relu(x), 1)
        return self.head(F.relu(self.fc(x)))


class DoubleConv(nn.Module):
    def __init__(self, cin, cout):
        super().__init__()
        self.a = nn.Conv2d(cin, cout, 3, padding=1)
        self.b = nn.Conv2d(cout, cout, 3, padding=1)

    def forward(self, x):
        return F.relu(self.b(F.relu(self.a(x))))


class UNet(nn.Module):
    def __init__(self, cin=3, channels=(16, 32, 64)):
        super().__init__()
        c1, c2, c3 = channels
        self.enc1 = DoubleConv(cin, c1)
        self.enc2 = DoubleConv(c1, c2)
        self.mid = DoubleConv(c2, c3)
        self.up2 = nn.ConvTranspose2d(c3, c2, 2, stride=2)
        self.dec2 = DoubleConv(2 * c2, c2)
        self.up1 = nn.ConvTranspose2d(c2, c1, 2, stride=2)
        self.dec1 = DoubleConv(2 * c1, c1)
        self.out = nn.Conv2d(c1, 1, 1)

    def forward(self, x):
        e1 = self.enc1(x)
        e2 = self.enc2(F.max_pool2d(e1, 2))
        m = self.mid(F.max_pool2d(e2, 2))
        d2 = self.dec2(torch.cat([self.up2(m), e2], 1))
        d1 = self.dec1(torch.cat([self.up1(d2), e1], 1))
        return self.out(d1)


class LingUNet(nn.Module):
    """aviary's lingunet.rs layer for layer: per level a 3x3 stride-2 conv, instance norm
    (affine) and LeakyReLU, an instruction-conditioned 1x1 kernel per level from a linear layer
    of the L2-normalised sentence embedding; decoders of 3x3 conv, LeakyReLU, nearest x2
    upsampling, 3x3 conv; two outside scores from level 3 (two stride-2 convs, mean)."""

    def __init__(self, cin=35, size=64, levels=5, channels=48, text=50, kernels=24):
        super().__init__()
        c, k = channels, kernels
        self.c, self.k = c, k
        self.enc = nn.ModuleList([nn.Conv2d(cin if l == 0 else c, c, 3, stride=2, padding=1) for l in range(levels)])
        self.norm = nn.ModuleList([nn.InstanceNorm2d(c, affine=True) for _ in range(levels)])
        self.kern = nn.ModuleList([nn.Linear(text, k * c) for _ in range(levels)])
        self.dec_a = nn.ModuleList([nn.Conv2d(k if l + 1 == levels else k + c, c, 3, padding=1) for l in range(levels)])
        self.dec_b = nn.ModuleList([nn.Conv2d(c, 2 if l == 0 else c, 3, padding=1) for l in range(levels)])
        self.out_a = nn.Conv2d(c, c, 3, stride=2, padding=1)
        self.out_b = nn.Conv2d(c, 2, 3, stride=2, padding=1)

    def forward(self, x, text):
        b, _, n, _ = x.shape
        text = text / text.norm(dim=1, keepdim=True).clamp_min(1e-6)
        skips, level3 = [], None
        for l, (enc, norm, kern) in enumerate(zip(self.enc, self.norm, self.kern)):
            x = F.leaky_relu(norm(enc(x)), 0.01)
            if l == 2:
                level3 = x
            kk = kern(text).reshape(b, self.k, self.c)
            bb, cc, h, w = x.shape
            skips.append(torch.bmm(kk, x.reshape(bb, cc, h * w)).reshape(bb, self.k, h, w))
        up = None
        for l in reversed(range(len(self.enc))):
            inp = skips[l] if up is None else torch.cat([skips[l], up], 1)
            y = F.leaky_relu(self.dec_a[l](inp), 0.01)
            y = F.interpolate(y, scale_factor=2, mode="nearest")
            y = self.dec_b[l](y)
            up = y if l == 0 else F.leaky_relu(y, 0.01)
        outside = self.out_b(F.leaky_relu(self.out_a(level3), 0.01)).mean(dim=(2, 3))
        cells = up.reshape(b, 2, n * n)
        return torch.cat([cells[:, 0], outside[:, :1]], 1), torch.cat([cells[:, 1], outside[:, 1:]], 1)


class ResidualBlock(nn.Module):
    """feature_net.rs: x + 2 x (instance norm, 3x3 conv, LeakyReLU), the skip average-pooled."""

    def __init__(self, c, stride):
        super().__init__()
        self.na, self.ca = nn.InstanceNorm2d(c, affine=True), nn.Conv2d(c, c, 3, stride=stride, padding=1)
        self.nb, self.cb = nn.InstanceNorm2d(c, affine=True), nn.Conv2d(c, c, 3, padding=1)
        self.stride = stride

    def forward(self, x):
        y = F.leaky_relu(self.ca(self.na(x)), 0.01)
        y = F.leaky_relu(self.cb(self.nb(y)), 0.01)
        skip = F.avg_pool2d(x, self.stride) if self.stride > 1 else x
        return skip + y


class FeatureNet(nn.Module):
    """drif's ResNet13S as feature_net.rs: per-frame standardisation, 3 -> 32 conv, six blocks
    (strides 2, 1, 2, 1, 1, 1)."""

    def __init__(self, c=32):
        super().__init__()
        self.stem = nn.Conv2d(3, c, 3, padding=1)
        self.blocks = nn.ModuleList([ResidualBlock(c, s) for s in [2, 1, 2, 1, 1, 1]])

    def forward(self, x):
        b = x.shape[0]
        flat = x.reshape(b, -1)
        x = ((flat - flat.mean(1, keepdim=True)) / flat.std(1, unbiased=False, keepdim=True).clamp_min(1e-5)).reshape(x.shape)
        x = F.leaky_relu(self.stem(x), 0.01)
        for blk in self.blocks:
            x = blk(x)
        return x


class TextEncoder(nn.Module):
    def __init__(self, vocab=11, dim=50):
        super().__init__()
        self.emb = nn.Embedding(vocab, dim)
        self.lstm = nn.LSTM(dim, dim, batch_first=True)

    def forward(self, words):
        _, (h, _) = self.lstm(self.emb(words))
        return h[-1]


def sample(source, taps, weights):
    """A bilinear sampler as projection.rs: 4 gathered taps per point, weighted and summed."""
    c = source.shape[0]
    flat = source.reshape(c, -1)
    return sum(flat[:, taps[k]] * weights[k] for k in range(4))


class Stage1(nn.Module):
    """PVN2 Stage 1 as stage1.rs: features of a flight's frames, each projected onto the 32x32
    global map and blended by the leaky integrator (lambda 0.2, unseen cells kept), resampled
    into the 64x64 egocentric map with 3 planes (coverage, inside, start), LingUNet under the
    instruction. The projection and resampling taps are fixed random ones of the same sizes
    (the arithmetic, not the geometry, is what is timed); the vocabulary is the benchmark
    instruction's 10 words and the unknown word, as aviary's."""

    def __init__(self, frames, g=torch.Generator().manual_seed(1)):
        super().__init__()
        self.features, self.text, self.lingunet = FeatureNet(), TextEncoder(), LingUNet()
        n, e, fw, fh = 32, 64, 32, 24
        self.proj = [(torch.randint(0, fw * fh, (4, n * n), generator=g), torch.rand(4, 1, n * n, generator=g) / 4) for _ in range(frames)]
        self.ego = [(torch.randint(0, n * n, (4, e * e), generator=g), torch.rand(4, 1, e * e, generator=g) / 4) for _ in range(frames)]
        self.cov = [torch.rand(n * n, generator=g) for _ in range(frames)]
        self.planes = torch.rand(frames, 3, e, e, generator=g)

    def forward(self, frames, words):
        feats = self.features(frames)
        t, c = feats.shape[:2]
        n, e = 32, 64
        m = torch.zeros(c, n * n)
        inputs = []
        for i in range(t):
            obs = sample(feats[i], *self.proj[i])
            cov = self.cov[i]
            m = 0.8 * m + 0.2 * obs * cov + 0.2 * m * (1 - cov)
            inputs.append(sample(m, *self.ego[i]).reshape(1, c, e, e))
        x = torch.cat([torch.cat(inputs, 0), self.planes], 1)
        text = self.text(words).expand(t, -1)
        return self.lingunet(x, text)


def soft_ce(logits, target):
    return -(F.log_softmax(logits, 1) * target).sum() / logits.shape[0]


def binned_ce(logits, labels):
    b = logits.shape[0]
    return F.cross_entropy(logits.reshape(b * 18, 100), labels.reshape(b * 18))


def params(m):
    return sum(p.numel() for p in m.parameters() if p.requires_grad)


def train_rate(model, x, loss_fn, target, seconds, params_of=None):
    owner = params_of if params_of is not None else model
    opt = torch.optim.Adam(owner.parameters(), lr=1e-3)
    owner.train()

    def step():
        opt.zero_grad(set_to_none=True)
        loss = loss_fn(model(x), target)
        loss.backward()
        opt.step()

    for _ in range(3):
        step()
    n = 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds or n < 5:
        step()
        n += 1
    return n * x.shape[0] / (time.perf_counter() - t0)


def latency_ms(model, x, seconds, module=None):
    (module if module is not None else model).eval()
    with torch.no_grad():
        for _ in range(3):
            model(x)
        n = 0
        t0 = time.perf_counter()
        while time.perf_counter() - t0 < seconds or n < 10:
            model(x)
            n += 1
    return 1000.0 * (time.perf_counter() - t0) / n


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--seconds", type=float, default=3.0, help="least seconds per measurement")
    a = ap.parse_args()
    torch.manual_seed(0)
    g = torch.Generator().manual_seed(0)
    out = {
        "backend": "pytorch-cpu",
        "torch": torch.__version__,
        "threads": torch.get_num_threads(),
        # The vector path PyTorch's own CPU kernels dispatched to (oneDNN picks its own too).
        "cpu_capability": getattr(torch.backends.cpu, "get_cpu_capability", lambda: "unknown")(),
    }

    for name, h, w in [("resnet8_64x64_batch32", 64, 64), ("resnet8_128x96_batch32", 96, 128)]:
        m = ResNet8(height=h, width=w)
        x = torch.rand(32, 4, h, w, generator=g)
        y = torch.randint(0, 100, (32, 18), generator=g)
        out[name + "_samples_per_s"] = train_rate(m, x, binned_ce, y, a.seconds)
        out[name.split("_batch")[0] + "_params"] = params(m)
        out[name.split("_batch")[0] + "_latency_batch1_ms"] = latency_ms(m, x[:1], a.seconds / 3)

    u = UNet()
    x = torch.rand(16, 3, 64, 64, generator=g)
    y = (torch.rand(16, 1, 64, 64, generator=g) > 0.8).float()
    out["unet_64x64_batch16_samples_per_s"] = train_rate(u, x, F.binary_cross_entropy_with_logits, y, a.seconds)
    out["unet_params"] = params(u)
    out["unet_64x64_latency_batch1_ms"] = latency_ms(u, x[:1], a.seconds / 3)

    frames, n = 10, 64
    lu = LingUNet()
    x = torch.rand(frames, 35, n, n, generator=g)
    text = torch.rand(frames, 50, generator=g)
    yt = torch.rand(frames, n * n + 1, generator=g)
    yt = yt / yt.sum(1, keepdim=True)
    yg = torch.rand(frames, n * n + 1, generator=g)
    yg = yg / yg.sum(1, keepdim=True)
    out["lingunet_64x64_batch10_maps_per_s"] = train_rate(
        lambda inp: lu(inp, text), x, lambda o, y: soft_ce(o[0], y[0]) + soft_ce(o[1], y[1]), (yt, yg), a.seconds, params_of=lu)
    out["lingunet_params"] = params(lu)
    s1 = Stage1(frames)
    rgb = torch.rand(frames, 3, 96, 128, generator=g)
    words = torch.randint(0, 11, (1, 10), generator=g)
    out["pvn2_stage1_frames_per_s"] = train_rate(
        lambda inp: s1(inp, words), rgb, lambda o, y: soft_ce(o[0], y[0]) + soft_ce(o[1], y[1]), (yt, yg), a.seconds, params_of=s1)
    out["pvn2_stage1_params"] = params(s1)
    out["lingunet_64x64_latency_batch1_ms"] = latency_ms(lambda inp: lu(inp, text[:1]), x[:1], a.seconds / 3, module=lu)
    s1_one = Stage1(1)
    out["pvn2_stage1_latency_batch1_ms"] = latency_ms(lambda inp: s1_one(inp, words), rgb[:1], a.seconds / 3, module=s1_one)

    if a.json:
        print(json.dumps(out))
    else:
        for k, v in out.items():
            print(f"{k:40s} {v}")


if __name__ == "__main__":
    main()
