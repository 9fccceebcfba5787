#!/usr/bin/env python3
"""PyTorch peer of `aviary bench train`: the same ResNet8 and U-Net, the same protocol.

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


def binned_ce(logits, labels):
    b = logits.shape[0]
    return F.cross_entropy(logits.reshape(b * 18, 100), labels.reshape(b * 18))


def params(m):
    return sum(p.numel() for p in m.parameters() if p.requires_grad)


def train_rate(model, x, loss_fn, target, seconds):
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    model.train()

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


def latency_ms(model, x, seconds):
    model.eval()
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
    out = {"backend": "pytorch-cpu", "torch": torch.__version__, "threads": torch.get_num_threads()}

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

    if a.json:
        print(json.dumps(out))
    else:
        for k, v in out.items():
            print(f"{k:40s} {v}")


if __name__ == "__main__":
    main()
