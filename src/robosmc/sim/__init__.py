"""Simulation: the sampled-data loop (:mod:`.loop`), its driver (:mod:`.simulate`) and the
record of a run (:mod:`.result`). ``robosmc.simulate`` is :func:`.simulate.simulate`."""
