"""PyTorch CPU peer of `countertop bench alexnet`: the same two AlexNet architectures (grouped
convs, LRN with the paper's constants, or without LRN), SGD with momentum and weight decay, the
same batch and thread count; prints `images_per_s <value>` (the best of three timings of ITERS
steps, after a warm-up step). With MODE `score`, the steps are evaluation forward passes and
softmaxes under `torch.no_grad()` (what scoring proposals does) instead of SGD steps.
Usage: bench_train.py ARCH BATCH ITERS OUTPUTS [LRN 1|0] [THREADS] [MODE train|score].
Exits with status 3 when torch cannot be imported."""
import sys
import time

try:
    import torch
    from torch import nn
except ImportError as e:
    print(f"{e}", file=sys.stderr)
    sys.exit(3)

SPECS = {
    # input, channels, (k1, s1, p1), fc
    "alexnet": (227, [96, 256, 384, 384, 256], (11, 4, 0), 4096),
    "alexnet_small": (64, [48, 64, 96, 96, 64], (5, 2, 2), 256),
}


def net(arch, outputs, with_lrn=True):
    side, c, (k1, s1, p1), fc = SPECS[arch]
    # burn and the paper: b = a / (2 + 1e-4 * sum a^2)^0.75; torch divides alpha by size.
    lrn = (lambda: nn.LocalResponseNorm(5, alpha=5e-4, beta=0.75, k=2.0)) if with_lrn else (lambda: nn.Identity())
    pool = lambda: nn.MaxPool2d(3, 2)
    n = side
    n = (n + 2 * p1 - k1) // s1 + 1
    for _ in range(3):
        n = (n - 3) // 2 + 1
    return side, nn.Sequential(
        nn.Conv2d(3, c[0], k1, s1, p1), nn.ReLU(), lrn(), pool(),
        nn.Conv2d(c[0], c[1], 5, 1, 2, groups=2), nn.ReLU(), lrn(), pool(),
        nn.Conv2d(c[1], c[2], 3, 1, 1), nn.ReLU(),
        nn.Conv2d(c[2], c[3], 3, 1, 1, groups=2), nn.ReLU(),
        nn.Conv2d(c[3], c[4], 3, 1, 1, groups=2), nn.ReLU(), pool(),
        nn.Flatten(),
        nn.Linear(c[4] * n * n, fc), nn.ReLU(), nn.Dropout(0.5),
        nn.Linear(fc, fc), nn.ReLU(), nn.Dropout(0.5),
        nn.Linear(fc, outputs),
    )


def main():
    arch, batch, iters, outputs = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
    with_lrn = len(sys.argv) <= 5 or sys.argv[5] != "0"
    if len(sys.argv) > 6:
        torch.set_num_threads(int(sys.argv[6]))
    torch.manual_seed(0)
    side, model = net(arch, outputs, with_lrn)
    opt = torch.optim.SGD(model.parameters(), lr=0.001, momentum=0.9, weight_decay=5e-4)
    loss_fn = nn.CrossEntropyLoss()
    x = torch.rand(batch, 3, side, side) - 0.5
    y = torch.randint(0, outputs, (batch,))

    scoring = len(sys.argv) > 7 and sys.argv[7] == "score"
    if scoring:
        model.eval()

    def step():
        if scoring:
            with torch.no_grad():
                torch.softmax(model(x), 1)
            return
        opt.zero_grad()
        loss = loss_fn(model(x), y)
        loss.backward()
        opt.step()

    step()  # warm-up
    dt = float("inf")
    for _ in range(3):
        t = time.perf_counter()
        for _ in range(iters):
            step()
        dt = min(dt, time.perf_counter() - t)
    print(f"threads {torch.get_num_threads()} torch {torch.__version__}")
    print(f"images_per_s {batch * iters / dt:.3f}")


if __name__ == "__main__":
    main()
