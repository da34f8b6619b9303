"""Calibration of the model's assumed data to a paper: ``h2plant calibrate paper``.

The study (``model/calibration/paper.toml``, :mod:`.spec`) names the assumed data it may move,
each with its plausible range and the reason for it, and the targets it must meet, split in
advance into calibration targets (searched on) and validation targets (only reported): the
bands the paper's figure axes imply (:func:`h2plant.scenarios.analysis._judge_figures`), the
paper's claims and the abstract's comfort claim. :mod:`.evaluate` runs a candidate data set on
the FMUs (the paper's experiments through the scenario runner, the comfort roads through the
sweep's workers) and measures every target as a signed margin (:mod:`.targets`: >= 0 where it
holds); :mod:`.search` moves the data, stage by stage, to make every calibration margin
non-negative with the least change from the assumed values; :mod:`.report` writes what was
found, met or not, and why.
"""
