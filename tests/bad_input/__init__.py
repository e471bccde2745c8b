"""The bad-input battery: every kind of bad input the README or the book promises an answer for.

Each case runs the command line in-process through :func:`tests.bad_input.harness.run_cli` and
asserts its exit status, that what it printed on stderr is one line, and that no file outside
the output folder changed (:class:`tests.bad_input.harness.Snapshot`).
"""
