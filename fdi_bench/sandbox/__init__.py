"""The contestants' sandbox: contestant code (detectors and plug-in evaluators, built-in
or not) never runs in a process that holds a trace. Each contestant runs in a process of
its own, contained by the operating system before any of its code is imported; the
harness talks to it only through the transport: records and scores in read-only shared
memory, requests over a pipe, replies as JSON, never pickles.

- :mod:`~fdi_bench.sandbox.transport`: the shared memory records and scores travel in
  (sealed memory files, kept record buffers, named blocks), the framing of requests and
  replies, :func:`~fdi_bench.sandbox.transport.parse_reply` and the protocol's limits and
  statuses.
- :mod:`~fdi_bench.sandbox.server`: what runs inside the contestant process, the serving
  loop and its request handlers.
- :mod:`~fdi_bench.sandbox.client`: the harness side, :class:`~fdi_bench.sandbox.client.Sandbox`
  (starting, loading, warming up and asking a contestant, reading its replies), one per
  contestant per process (:func:`~fdi_bench.sandbox.client.sandbox_for`) and
  :func:`~fdi_bench.sandbox.client.begin_loading`.
- :mod:`~fdi_bench.sandbox.containment`: the operating-system containment (namespaces,
  seccomp, capabilities, rlimits, cgroups, file rules) and the hardening of the harness's
  own processes.
- :mod:`~fdi_bench.sandbox.landlock`: the Landlock system calls the file rules use.
- :mod:`~fdi_bench.sandbox.entrants`: who the contestants are (plain data: a detector is a
  :class:`~fdi_bench.sandbox.entrants.Contestant`), the reference bounds and unusable entries.
- :mod:`~fdi_bench.sandbox.names`: the row names a contestant may give itself, and how two
  equal names are told apart.

Nothing is re-exported here: importing one module (``containment`` for the command's
limits, say) does not import the others.
"""
