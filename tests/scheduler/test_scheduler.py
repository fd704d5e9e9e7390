"""--scheduler: what is accepted, what is a usage error, and an address nobody answers on."""

from __future__ import annotations

import logging
import socket
import time
from pathlib import Path

import pytest
from click.testing import CliRunner

from softprop_data.cli import main
from softprop_data.scheduler import Scheduler, SchedulerError, dask_client, parse_scheduler


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("local", Scheduler("local")),
        ("dask", Scheduler("dask")),
        ("dask://10.0.0.5:8786", Scheduler("dask", "tcp://10.0.0.5:8786")),
        ("dask://scheduler.lab:8786", Scheduler("dask", "tcp://scheduler.lab:8786")),
    ],
)
def test_the_three_kinds_of_scheduler_are_understood_and_print_as_given(text: str, expected: Scheduler) -> None:
    assert parse_scheduler(text) == expected
    assert str(parse_scheduler(text)) == text


@pytest.mark.parametrize(
    "text",
    [
        "",
        "threads",
        "Dask",
        "dask://",
        "dask://host",
        "dask://:8786",
        "dask://host:0",
        "dask://host:70000",
        "tcp://host:8786",
        "dask://a/b:1",
    ],
)
def test_anything_else_is_refused_with_the_accepted_forms(text: str) -> None:
    with pytest.raises(SchedulerError, match=r"use local, dask .* or dask://HOST:PORT"):
        parse_scheduler(text)


@pytest.mark.parametrize("command", ["convert", "score"])
def test_a_bad_scheduler_on_the_command_line_is_a_usage_error(command: str, tmp_path: Path) -> None:
    source = tmp_path / "source.h5"
    source.write_bytes(b"")
    arguments = {
        "convert": ["convert", str(source), "-o", str(tmp_path / "out.h5")],
        "score": ["score", str(source), "--split", str(source), "--submission", str(source), "-o", str(tmp_path / "o")],
    }[command]
    result = CliRunner().invoke(main, [*arguments, "--scheduler", "spark"])
    assert result.exit_code == 2
    assert "--scheduler" in result.output and "dask://HOST:PORT" in result.output


def test_an_address_where_no_scheduler_answers_is_named_within_the_timeout() -> None:
    with socket.socket() as probe:  # a port that was free a moment ago: nobody listens there
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    started = time.monotonic()
    unreachable = dask_client(parse_scheduler(f"dask://127.0.0.1:{port}"), workers=1, timeout_s=1.0)
    with pytest.raises(SchedulerError, match=rf"dask://127\.0\.0\.1:{port}: no Dask scheduler answered"), unreachable:
        pass
    assert time.monotonic() - started < 10.0


def test_a_cluster_without_workers_is_refused_rather_than_waited_on() -> None:
    from distributed import LocalCluster

    with LocalCluster(
        n_workers=0,
        processes=True,
        dashboard_address=None,
        scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
        silence_logs=logging.ERROR,
    ) as empty:
        address = "dask://" + empty.scheduler_address.removeprefix("tcp://")
        idle = dask_client(parse_scheduler(address), workers=1)
        with pytest.raises(SchedulerError, match=r"has no worker.*start workers"), idle:
            pass
