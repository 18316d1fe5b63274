"""Frames/s of preset=td3 against preset=tuned, of its update fused against autograd, and
with its critics' LayerNorm against without, in one run, on one core.

    .venv/bin/python bench/presets.py [--pairs 3]

cartpole_swingup, 20k frames after each preset's own warm-up (tuned: 4000 random frames and
action repeat 2; td3: 10,000 and repeat 1), one torch thread pinned to one core,
alternating tuned / td3 / td3 with agent.update=autograd / td3 with
network.critic_layer_norm=false in fresh processes; frames/s over
the frames after the first episode past warm-up (bench/population.py's window). Writes
bench/results/presets.json.
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
from pathlib import Path

from machine import cpu_model
from population import run

RESULTS = Path(__file__).resolve().parent / "results" / "presets.json"
TIMING = {  # frames per episode, frames to run, warm-up frames
    "tuned": {"cartpole_swingup": (1000, 26000, 4000)},
    "td3": {"cartpole_swingup": (1000, 32000, 10000)},
}
ROWS = {  # name: (preset, extra overrides)
    "tuned": ("tuned", ()),
    "td3": ("td3", ()),
    "td3_autograd": ("td3", ("agent.update=autograd",)),
    "td3_no_layernorm": ("td3", ("network.critic_layer_norm=false",)),
}
RATIOS = {  # label: (the result's key, the run divided by, the run)
    "td3 / tuned": ("ratios_td3_over_tuned", "tuned", "td3"),
    "td3 fused / autograd": ("ratios_fused_over_autograd", "td3_autograd", "td3"),
    "td3 with LayerNorm / without": ("ratios_layernorm_over_none", "td3_no_layernorm", "td3"),
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pairs", type=int, default=3)
    args = parser.parse_args()
    import torch

    fps: dict[str, list[float]] = {name: [] for name in ROWS}
    with tempfile.TemporaryDirectory() as tmp_name:
        for _ in range(args.pairs):
            for name, (preset, extra) in ROWS.items():
                warmup = TIMING[preset]["cartpole_swingup"][2]
                over = (f"preset={preset}", f"agent.warmup_frames={warmup}", *extra)
                fps[name].append(run("cartpole_swingup", 1, Path(tmp_name), over, TIMING[preset]))

    def ratios(a: str, b: str) -> list[float]:
        return [y / x for x, y in zip(fps[a], fps[b], strict=True)]

    out: dict = {"machine": {"cpu": cpu_model(), "torch": torch.__version__}, "task": "cartpole_swingup"}
    out["fps"] = fps
    for key, below, above in RATIOS.values():
        out[key] = ratios(below, above)
        out["median_" + key.removeprefix("ratios_")] = statistics.median(out[key])
    print(f"CPU: {out['machine']['cpu']}; torch {torch.__version__}; one thread")
    print("| run | frames/s (median) | per pair |")
    print("|---|---|---|")
    for name, values in fps.items():
        print(f"| {name} | {statistics.median(values):.0f} | {', '.join(f'{v:.0f}' for v in values)} |")
    for label, (key, _, _) in RATIOS.items():
        rs = out[key]
        print(f"{label}: {statistics.median(rs):.2f}x (pairs: {', '.join(f'{r:.2f}' for r in rs)})")
    RESULTS.write_text(json.dumps(out, indent=2) + "\n")
    print(f"wrote {RESULTS}")


if __name__ == "__main__":
    main()
