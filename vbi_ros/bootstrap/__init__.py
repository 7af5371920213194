"""References without a survey: a bridge inventory + a fleet's passes -> bootstrapped references.

Modules: :mod:`.inventory` (GeoJSON), :mod:`.passes` (one pass: geometry, locate, ends),
:mod:`.consensus` (frames, robust ends, uncertainty, GPS), :mod:`.bridge` (one bridge: decision,
seed signature, refinement), :mod:`.run` (a library: REFDIR + bootstrap.json),
:mod:`.fleet` (the same as Dask tasks inside ``vbi-ros fleet --inventory``).
"""
