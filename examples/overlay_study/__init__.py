"""The force-overlay study of the thesis (ch. 5.3), reproduced on the emulated iiwa 14.

Run from the repository root: ``python -m examples.overlay_study --help``; the write-up is
examples/overlay_study.md. As a library:

    from examples.overlay_study import Setup, RunSpec, run_one, sweep, quick_sweep
    record = run_one(RunSpec("lissajous", "XZ", 7.5, 3.0, seed=0), Setup(contact="rigid"))

Modules, one idea each: parameters (the sweep and its seeds), contact (named contact models),
variability (run-to-run draws: unpaired runs as on a robot), run (one run through LibIiwa), sweep
(streaming and resume, on cabinet_emulator.executor), report (figures and table), inference (the
statistics: nulls of the "up to" reductions, power under FDR control), noise_report (the
report's section on noise and selection), confirm (a sweep's best tested on fresh runs).
"""

from .contact import CONTACT_MODELS, ContactModel, UnsupportedContactModel
from .parameters import RunSpec, full_sweep, quick_sweep
from .report import write_report
from .run import Setup, run_one
from .sweep import load_records, sweep
from .variability import PRESETS

__all__ = ["CONTACT_MODELS", "ContactModel", "UnsupportedContactModel", "RunSpec", "full_sweep", "quick_sweep",
           "Setup", "run_one", "sweep", "load_records", "write_report", "PRESETS"]
