"""Exit statuses of the `etilc` commands, in one place."""

from __future__ import annotations

EXIT_OK = 0
EXIT_ERROR = 1  # a project error, printed as `ERROR: ...`
EXIT_DIVERGED = 2  # offline: the closed loop diverged
EXIT_ABORTED = 3  # launch: the trial manager aborted the trial
EXIT_USAGE = 64  # a command-line usage error: unknown option, bad option value (sysexits' EX_USAGE)
EXIT_INTERRUPTED = 130  # Ctrl-C
EXIT_TERMINATED = 143  # launch: SIGTERM (128 + 15); the summary says "interrupted"
