"""shrinkfold.sim: the fold simulator (hexahedral shape matching, paper Eq. 1-2).

Not part of this release yet: ``shrinkfold build`` skips the simulation stage and writes no
``folded*.ply`` / ``metrics.json``.
"""
