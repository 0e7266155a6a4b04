"""Simulation: the front door (:mod:`.simulate`), the sampled-data loop (:mod:`.loop`) and its
inputs (:mod:`.kernel_io`), one run of it (:mod:`.drive`), the batched engine (:mod:`.batch`,
:mod:`.lanes`), the door loop for URDF robots (:mod:`.doors`) and the records of runs
(:mod:`.result`). ``robosmc.simulate`` is :func:`.simulate.simulate`."""
