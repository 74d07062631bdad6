"""Skybrush's show formats: the per-drone binary ``.skyb`` and the whole-show ZIP ``.skyc``.

Written from the formats' public descriptions (docs/skybrush.md), independently of Skybrush's
own code: :mod:`fleet.skybrush.bezier` fits and evaluates the Bezier segments, :mod:`.lights`
the light-program bytecode, :mod:`.skyb` and :mod:`.skyc` the two containers and
:mod:`.convert` the passage between a planned show and Skybrush's frame and units.
"""
