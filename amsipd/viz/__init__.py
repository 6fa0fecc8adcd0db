"""The viewing: what the daemon and ``amsipd record`` show a person, in a layer of its own below
the runtime. The scene as numpy arrays (:mod:`.scene`), the Foxglove messages, live server and
MCAP channels (:mod:`.foxglove_view`), the filter on what Foxglove clients send
(:mod:`.client_errors`), MCAP files that stop cleanly on a full disk (:mod:`.mcap`) and the
viewer process the daemon runs them in (:mod:`.viewer_process`). The runtime's viewing stage
(:mod:`amsipd.runtime.viewing`) only hands it the frames."""
