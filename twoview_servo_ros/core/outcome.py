"""How a servo run ends: one vocabulary for sim, sweep, synth, replay and ``servo/state``.

Every run ends in exactly one of ``END_REASONS``:

- ``converged``: the controller's own verdict fired (the robot believes it is at the goal);
- ``timed_out``: the run reached its duration without that verdict;
- ``target_lost``: a valid model was had, then none for ``give_up_s`` of servo time (the
  scene left the view, or the matches fell away);
- ``no_model``: no valid model at all for the first ``give_up_s`` of servo time;
- ``interrupted``: a person or a supervisor stopped it (SIGINT, SIGTERM);
- ``error``: the run broke (a node died, a setup step timed out);
- ``bad_camera``: the camera cannot be used as it describes itself (a ``camera_info`` with an
  unknown distortion model or the wrong coefficient count): the robot stops at once.

Exit codes of the ``twoview-servo`` subcommands follow from it (``exit_code``): 0 converged
or done, 3 finished without converging, 130 interrupted, 1 runtime error; 2 is bad input:
raised before a run starts, or a camera that turns out unusable mid-run (``bad_camera``).
"""
from __future__ import annotations

# appended only: servo/state's end_code is an index into this tuple, and bags keep it
END_REASONS: tuple[str, ...] = ('converged', 'timed_out', 'target_lost', 'no_model',
                                'interrupted', 'error', 'bad_camera')
NOT_CONVERGED = ('timed_out', 'target_lost', 'no_model')

EXIT_OK, EXIT_RUNTIME, EXIT_BAD_INPUT, EXIT_NOT_CONVERGED, EXIT_INTERRUPTED = 0, 1, 2, 3, 130
EXIT_CODES_HELP = ('exit codes: 0 converged (or done), 3 finished without converging, '
                   '2 bad input, 1 runtime error, 130 interrupted')


def check_reason(reason: str) -> str:
    """``reason`` if it is one of ``END_REASONS``; else ValueError naming the known ones."""
    if reason not in END_REASONS:
        raise ValueError(f'unknown end reason {reason!r}; known: {END_REASONS}')
    return reason


def exit_code(reason: str) -> int:
    """The exit code of a run that ended for ``reason``."""
    check_reason(reason)
    if reason == 'converged':
        return EXIT_OK
    if reason == 'interrupted':
        return EXIT_INTERRUPTED
    if reason == 'error':
        return EXIT_RUNTIME
    if reason == 'bad_camera':
        return EXIT_BAD_INPUT
    return EXIT_NOT_CONVERGED
