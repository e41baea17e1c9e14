"""The score of docs/results/sim3/criteria-depth-filter.txt from this folder's runs (run from the repo root)."""

import json
from pathlib import Path

LOOKS = ["none", "wood", "dark", "bright-specular", "noisy-depth", "camera-off"]
HERE = Path(__file__).parent

for name in ["none", "median", "median-level", "median-level-far"]:
    looks = next(iter(json.loads((HERE / f"transfer-{name}.json").read_text())["checkpoints"].values()))[
        "settings"
    ]
    blocks = json.loads((HERE / f"random-30-{name}.json").read_text())
    figures = [looks[k]["grasp_success"] for k in LOOKS] + [blocks["grasp_success"]]
    cleared = sum(looks[k]["tables_cleared"] for k in LOOKS)
    print(f"{name:17}", " ".join(f"{v:5.1f}" for v in figures), f"score {sum(figures) / 7:.2f}",
          f"looks {cleared} of 120, 30 blocks {sum(t['cleared'] for t in blocks['trials'])} of 10")  # fmt: skip
