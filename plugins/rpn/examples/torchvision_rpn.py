"""torchvision peer of `countertop bench rpn`: torchvision's RegionProposalNetwork (its
AnchorGenerator, RPNHead, Matcher, sampler, box coder and losses) on the same backbone as ours
(the AlexNet plugin's conv layers, He-uniform initialised), trained with SGD on the same
images, boxes, schedule and hyper-parameters, then proposing on the test images.

Usage: torchvision_rpn.py JOB_DIR. Reads JOB_DIR/job.json (written by the bench), writes
JOB_DIR/out.json: {"train_seconds", "propose_seconds", "losses", "proposals": [[[x1, y1, x2,
y2], ...] per test image] in input pixels, best first}. Exits with status 3 when torch or
torchvision cannot be imported."""
import json
import os
import sys
import time

try:
    import numpy as np
    import torch
    from torch import nn
    from PIL import Image
    from torchvision.models.detection.anchor_utils import AnchorGenerator
    from torchvision.models.detection.image_list import ImageList
    from torchvision.models.detection.rpn import RegionProposalNetwork, RPNHead
except ImportError as e:
    print(f"{e}", file=sys.stderr)
    sys.exit(3)

SPECS = {
    # channels, (k1, s1, p1), grouped, lrn
    "alexnet_small": ([48, 64, 96, 96, 64], (5, 2, 2), True, True),
    "alexnet": ([96, 256, 384, 384, 256], (11, 4, 0), True, True),
    "alexnet_torchvision": ([64, 192, 384, 256, 256], (11, 4, 2), False, False),
}


def backbone(arch, lrn_on):
    c, (k1, s1, p1), grouped, lrn_default = SPECS[arch]
    lrn_on = lrn_default if lrn_on is None else lrn_on
    g = 2 if grouped else 1
    lrn = (lambda: nn.LocalResponseNorm(5, alpha=5e-4, beta=0.75, k=2.0)) if lrn_on else (lambda: nn.Identity())
    layers = nn.Sequential(
        nn.Conv2d(3, c[0], k1, s1, p1), nn.ReLU(), lrn(), nn.MaxPool2d(3, 2),
        nn.Conv2d(c[0], c[1], 5, 1, 2, groups=g), nn.ReLU(), lrn(), nn.MaxPool2d(3, 2),
        nn.Conv2d(c[1], c[2], 3, 1, 1), nn.ReLU(),
        nn.Conv2d(c[2], c[3], 3, 1, 1, groups=g), nn.ReLU(),
        nn.Conv2d(c[3], c[4], 3, 1, 1, groups=g), nn.ReLU(),
    )
    for m in layers:
        if isinstance(m, nn.Conv2d):
            nn.init.kaiming_uniform_(m.weight, a=0.0, nonlinearity="relu")
            nn.init.zeros_(m.bias)
    return layers, c[4]


def tensor(path, mean, scale, flip):
    a = np.asarray(Image.open(path).convert("RGB"), dtype=np.float32)
    if flip:
        a = a[:, ::-1, :]
    a = (a - np.asarray(mean, dtype=np.float32)) * scale
    return torch.from_numpy(np.ascontiguousarray(a.transpose(2, 0, 1)))[None]


def main():
    job_dir = sys.argv[1]
    job = json.load(open(os.path.join(job_dir, "job.json")))
    p = job["params"]
    torch.manual_seed(job["seed"])
    torch.set_num_threads(job["threads"])
    body, channels = backbone(p["backbone"], p.get("lrn"))
    sizes = tuple(int(s) for s in p["anchor_sizes"])
    anchors = AnchorGenerator(sizes=(sizes,), aspect_ratios=(tuple(p["aspect_ratios"]),))
    head = RPNHead(channels, len(sizes) * len(p["aspect_ratios"]))
    # Proposals made while training are not used by the loss: one kept, the least work.
    rpn = RegionProposalNetwork(
        anchors, head, p["fg_iou"], p["bg_iou"], p["batch_per_image"], p["positive_fraction"],
        pre_nms_top_n=dict(training=1, testing=p["pre_nms_top_n"]),
        post_nms_top_n=dict(training=1, testing=p["budget_per_frame"]),
        nms_thresh=p["nms_iou"],
    )
    model = nn.ModuleDict({"body": body, "rpn": rpn})
    opt = torch.optim.SGD(model.parameters(), lr=p["learning_rate"], momentum=p["momentum"],
                          weight_decay=p["weight_decay"])
    mean, scale = job["mean"], job["pixel_scale"]
    images = job["images"]
    loaded = [tensor(os.path.join(job_dir, im["file"]), mean, scale, False) for im in images]
    losses = []
    model.train()
    t0 = time.perf_counter()
    for i, flip in job["schedule"]:
        x = loaded[i]
        boxes = torch.tensor(images[i]["boxes"], dtype=torch.float32).reshape(-1, 4)
        if flip:
            x = torch.flip(x, dims=[3])
            w = x.shape[3]
            boxes = torch.stack([w - boxes[:, 2], boxes[:, 1], w - boxes[:, 0], boxes[:, 3]], dim=1)
        feats = body(x)
        il = ImageList(x, [(x.shape[2], x.shape[3])])
        _, l = rpn(il, {"0": feats}, [{"boxes": boxes}])
        loss = l["loss_objectness"] + l["loss_rpn_box_reg"]
        if not torch.isfinite(loss):
            print(f"diverged at step {len(losses) + 1}", file=sys.stderr)
            sys.exit(1)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss))
    train_s = time.perf_counter() - t0
    model.eval()
    out = []
    t0 = time.perf_counter()
    with torch.no_grad():
        for f in job["test"]:
            x = tensor(os.path.join(job_dir, f), mean, scale, False)
            feats = body(x)
            boxes, _ = rpn(ImageList(x, [(x.shape[2], x.shape[3])]), {"0": feats})
            out.append(boxes[0].tolist())
    prop_s = time.perf_counter() - t0
    json.dump({"train_seconds": train_s, "propose_seconds": prop_s, "losses": losses, "proposals": out,
               "versions": f"torch {torch.__version__}, torchvision {__import__('torchvision').__version__}"},
              open(os.path.join(job_dir, "out.json"), "w"))


main()
