"""``amsipd tune``: the 1-step GA's parameters searched by an Optuna study over scenes and seeds
(docs/tune.md).

Each trial runs the offline simulator (:func:`amsipd.offline.simulate.run`, the same runs as
``amsipd simulate --scan-every K``) over every scene and seed with one ``optimizer`` block and
scores it by GA / max, the GA's S against the global exploration's at t*. The global references
are computed once and kept on disk (:mod:`.cache`); the runs go to a process pool on this machine
or to a Dask cluster (:mod:`.engine`); the study lives in an Optuna journal file, so a study that
was stopped resumes where it stopped (:mod:`.study`).

Optuna is the optional extra ``tune``, Dask distributed the extra ``cluster``; nothing else in
amsipd imports this package.
"""
