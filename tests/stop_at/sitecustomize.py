"""Test-only (on ``PYTHONPATH`` only where tests/held_runs.py puts it): with
``KSPIN_TEST_STOP_AT=N`` in the environment, a training process stops itself (SIGSTOP) as it
begins iteration N + 1, that is with exactly N metrics rows written and any checkpoint due
at iteration N saved. A test that kills a run part-way then kills it at a known point,
whatever the machine's load, instead of racing it."""

import os

if os.environ.get("KSPIN_TEST_STOP_AT"):
    import signal

    from kspin.deep import run as _run

    _stop_at = int(os.environ["KSPIN_TEST_STOP_AT"])
    _step = _run.Run.step

    def _step_then_stop(self: _run.Run) -> dict[str, str]:
        if self.update == _stop_at:
            os.kill(os.getpid(), signal.SIGSTOP)
        return _step(self)

    _run.Run.step = _step_then_stop
