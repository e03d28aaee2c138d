"""Reference forward passes for the AlexNet plugin's pretrained import (its test runs this).

    python3 torch_forward.py LAYOUT OUT_DIR

LAYOUT is `torchvision` (torchvision.models.alexnet's own module tree, features.N /
classifier.N, saved as a PyTorch state dict `weights.pth`) or `caffe` (the grouped AlexNet
with LRN named conv1..fc8, as Caffe's bvlc_alexnet converted, saved as `weights.safetensors`).
Weights are PyTorch's default initialisation from seed 0; the input is two seeded random
images. Writes the weights, `x.f32` and `y.f32` (little-endian float32: the input
[2, 3, side, side] and the logits [2, outputs]) and `meta.json`.
"""

import json
import struct
import sys
from pathlib import Path

import torch
import torch.nn as nn

OUTPUTS = 1000


class Torchvision(nn.Module):
    # torchvision/models/alexnet.py, AlexNet.__init__ and forward.
    def __init__(self, num_classes=OUTPUTS):
        super().__init__()
        self.features = nn.Sequential(
            nn.Conv2d(3, 64, kernel_size=11, stride=4, padding=2),
            nn.ReLU(inplace=True),
            nn.MaxPool2d(kernel_size=3, stride=2),
            nn.Conv2d(64, 192, kernel_size=5, padding=2),
            nn.ReLU(inplace=True),
            nn.MaxPool2d(kernel_size=3, stride=2),
            nn.Conv2d(192, 384, kernel_size=3, padding=1),
            nn.ReLU(inplace=True),
            nn.Conv2d(384, 256, kernel_size=3, padding=1),
            nn.ReLU(inplace=True),
            nn.Conv2d(256, 256, kernel_size=3, padding=1),
            nn.ReLU(inplace=True),
            nn.MaxPool2d(kernel_size=3, stride=2),
        )
        self.avgpool = nn.AdaptiveAvgPool2d((6, 6))
        self.classifier = nn.Sequential(
            nn.Dropout(p=0.5),
            nn.Linear(256 * 6 * 6, 4096),
            nn.ReLU(inplace=True),
            nn.Dropout(p=0.5),
            nn.Linear(4096, 4096),
            nn.ReLU(inplace=True),
            nn.Linear(4096, num_classes),
        )

    def forward(self, x):
        x = self.avgpool(self.features(x))
        return self.classifier(torch.flatten(x, 1))


class Caffe(nn.Module):
    # bvlc_alexnet's layers (conv2, conv4, conv5 in two groups) with the paper's LRN: PyTorch's
    # LocalResponseNorm divides alpha by the size, so the paper's 1e-4 is 5e-4 here, k = 2.
    def __init__(self, num_classes=OUTPUTS):
        super().__init__()
        self.conv1 = nn.Conv2d(3, 96, 11, stride=4)
        self.conv2 = nn.Conv2d(96, 256, 5, padding=2, groups=2)
        self.conv3 = nn.Conv2d(256, 384, 3, padding=1)
        self.conv4 = nn.Conv2d(384, 384, 3, padding=1, groups=2)
        self.conv5 = nn.Conv2d(384, 256, 3, padding=1, groups=2)
        self.fc6 = nn.Linear(9216, 4096)
        self.fc7 = nn.Linear(4096, 4096)
        self.fc8 = nn.Linear(4096, num_classes)
        self.lrn = nn.LocalResponseNorm(5, alpha=5e-4, beta=0.75, k=2.0)
        self.pool = nn.MaxPool2d(3, 2)

    def forward(self, x):
        r = torch.relu
        x = self.pool(self.lrn(r(self.conv1(x))))
        x = self.pool(self.lrn(r(self.conv2(x))))
        x = r(self.conv3(x))
        x = r(self.conv4(x))
        x = self.pool(r(self.conv5(x)))
        x = torch.flatten(x, 1)
        return self.fc8(r(self.fc7(r(self.fc6(x)))))


def write_safetensors(path, tensors):
    """The safetensors format by hand (an 8-byte header length, a JSON header, raw data)."""
    header, blobs, offset = {}, [], 0
    for name, t in tensors.items():
        data = t.detach().contiguous().to(torch.float32).numpy().tobytes()
        header[name] = {"dtype": "F32", "shape": list(t.shape), "data_offsets": [offset, offset + len(data)]}
        blobs.append(data)
        offset += len(data)
    h = json.dumps(header).encode()
    h += b" " * ((8 - len(h) % 8) % 8)
    with open(path, "wb") as f:
        f.write(struct.pack("<Q", len(h)))
        f.write(h)
        for b in blobs:
            f.write(b)


def main():
    layout, out = sys.argv[1], Path(sys.argv[2])
    torch.manual_seed(0)
    torch.set_num_threads(1)
    model = (Torchvision() if layout == "torchvision" else Caffe()).eval()
    side = 224 if layout == "torchvision" else 227
    x = torch.randn(2, 3, side, side)
    with torch.no_grad():
        y = model(x)
    if layout == "torchvision":
        weights = "weights.pth"
        torch.save(model.state_dict(), out / weights)
    else:
        weights = "weights.safetensors"
        write_safetensors(out / weights, {k: v for k, v in model.state_dict().items()})
    (out / "x.f32").write_bytes(x.numpy().astype("<f4").tobytes())
    (out / "y.f32").write_bytes(y.numpy().astype("<f4").tobytes())
    meta = {"weights": weights, "side": side, "outputs": OUTPUTS, "torch": torch.__version__}
    (out / "meta.json").write_text(json.dumps(meta))


if __name__ == "__main__":
    main()
