"""What the figure modules share: where the files live (the repository root, docs/figures
with figures.json, the npz caches) and the few study parameters that more than one of compute,
records and plots uses (the fig3 flow-rate targets, the lambda fit windows, the cells across
the width of the local-rheology runs; the floor margin of a fit is
``ngfpetsc.quantities.floor_margin_depth``)."""
from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
FIG = ROOT / "docs" / "figures"
CACHE = ROOT / "runs" / "paper" / "results" / "figures_cache"
RECORD_PATH = FIG / "figures.json"

FIG2_ANGLES = ("26.1", "28.0")              # theta of the fig2 runs (fig2_theta*.toml)
FIG3_TARGETS = ("4.4", "15", "40", "91")      # Q* of the fig3 runs (fig3_w142_Q*.toml)
LAMBDA_WINDOWS = (5.0, 10.0, 20.0)            # lambda fit windows below z_top, in d
LOCAL_CELLS = 38            # cells across the width of both local-rheology curves (W = 19: 0.5 d)

