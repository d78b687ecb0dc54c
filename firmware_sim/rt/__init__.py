"""The realtime loop: the firmware's 1 kHz tick compiled, on its own thread, always running.

``fwsim --clock realtime`` runs :func:`kernel.rt_loop` (numba ``nogil``) on a thread of
its own from start to exit; the Python side (the node, :mod:`firmware_sim.scheduler`)
only exchanges fixed buffers with it and never delays a tick. ``docs/link.md``
("Clock, scheduler and timeouts") describes the loop, its threads and the buffers.

- ``clock``: the monotonic clock, deadline sleeps and acquire/release words, compiled;
  the thread's set-up (timer slack, SCHED_FIFO).
- ``layout``: :class:`~firmware_sim.rt.layout.LoopBuffers`, the rings, slots and
  counters both sides share, and their layout.
- ``kernel``: the compiled loop.
- ``loop``: :class:`~firmware_sim.rt.loop.RealtimeLoop`, its Python side (start, stop,
  commands, reading the rings, timing).
- ``experiment``: :class:`~firmware_sim.rt.experiment.LoopExperiment`, an experiment the
  loop runs, with the engine experiment's interface.
- ``operation``: what runs between experiments, from the parameters (pure).
"""
