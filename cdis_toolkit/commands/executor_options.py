"""The flags that choose where the scenes of a DATASET run: ``--executor``, ``--jobs``,
``--scheduler``, ``--resources``; shared by ``cdis segment``, ``cdis masks`` and
``cdis convert``."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any, TypeVar

import click

from cdis_toolkit.errors import CdisError

if TYPE_CHECKING:  # cdis_toolkit.batch is imported when a dataset runs, not for --help
    from cdis_toolkit.batch import BatchSummary, Executor

F = TypeVar("F", bound=Callable[..., Any])

__all__ = ["ExecutorChoice", "executor_flags", "executor_options", "parse_resources", "report"]


def parse_resources(pairs: Sequence[str]) -> dict[str, float]:
    """``GPU=1`` pairs as a Dask resources mapping."""
    resources: dict[str, float] = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        try:
            amount = float(value)
        except ValueError:
            amount = -1.0
        if not sep or not key or amount <= 0:
            raise click.BadParameter(f"{pair!r}: expected NAME=AMOUNT with a positive amount, "
                                     "e.g. GPU=1", param_hint="--resources")
        resources[key] = amount
    return resources


class ExecutorChoice:
    """The executor flags as given; :meth:`factory` makes the executor when work is found."""

    def __init__(self, executor: str, jobs: int | None, scheduler: str | None,
                 resources: Sequence[str]) -> None:
        self.executor = executor
        self.jobs = jobs
        self.scheduler = scheduler
        self.resources = parse_resources(resources)
        if executor == "local" and (scheduler is not None or self.resources):
            raise CdisError("--scheduler and --resources go with --executor dask")

    def factory(self) -> Callable[[int], Executor]:
        """Makes the executor for a number of scenes to run."""
        from cdis_toolkit.batch import make_executor

        return lambda scenes: make_executor(self.executor, self.jobs, self.scheduler,
                                            self.resources, scenes)


JOBS_DEFAULT = "one per core"


def executor_flags(jobs_default: str = JOBS_DEFAULT, scope: str = "DATASET only"
                   ) -> Callable[[F], F]:
    """The executor flags (``executor``, ``jobs``, ``scheduler``, ``resources``);
    ``jobs_default`` says in the help what happens without ``--jobs``, ``scope`` when the
    flags apply."""
    options = [
        click.option("--executor", "executor", type=click.Choice(["local", "dask"]),
                     default="local", show_default=True,
                     help=f"{scope}: where scenes run: local worker processes, or a Dask "
                          "cluster."),
        click.option("--jobs", "-j", "jobs", type=click.IntRange(min=1), default=None,
                     help=f"{scope}: scenes at once (local: worker processes, default "
                          f"{jobs_default}; 1 runs in this process, for debugging; dask "
                          "without --scheduler: workers of the local cluster)."),
        click.option("--scheduler", "scheduler", metavar="ADDRESS", default=None,
                     help="--executor dask: scheduler address (tcp://host:port) or scheduler "
                          "file; default: start a local cluster."),
        click.option("--resources", "resources", multiple=True, metavar="NAME=AMOUNT",
                     help="--executor dask: Dask resources each scene needs, e.g. GPU=1 "
                          "(repeatable)."),
    ]

    def decorate(command: F) -> F:
        for option in reversed(options):
            command = option(command)
        return command

    return decorate


executor_options = executor_flags()
"""The executor flags with the default of one job per core."""


def report(summary: BatchSummary) -> None:
    """Print the summary of a dataset run; a failed scene makes it an error (exit status 2,
    as for one bad scene)."""
    from cdis_toolkit.batch import FAILURES_FILE

    for line in summary.lines():
        click.echo(line)
    if not summary.ok:
        raise CdisError(f"{len(summary.failed)} of {summary.total} scenes failed: "
                        f"{', '.join(sorted(summary.failed))} (see "
                        f"{summary.out / FAILURES_FILE}; run the command again to retry them)")
