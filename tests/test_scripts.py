"""scripts/main.py: the main job's progress reaches logs when its output is not a terminal."""

from __future__ import annotations

import io
import logging
import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "scripts"))

import main as main_job  # noqa: E402  (scripts/main.py)


def test_main_job_writes_progress_lines_to_its_log_and_a_piped_stderr(tmp_path: Path) -> None:
    out = tmp_path / "run"
    env = {**os.environ, "PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    argv = [sys.executable, str(REPO / "scripts" / "main.py"), "--zones", "E", "--steps", "30", "--days", "2"]
    argv += ["--out", str(out), "--cache-dir", str(tmp_path / "cache"), "--log-interval", "0", "--threads", "1"]
    done = subprocess.run(argv, capture_output=True, text=True, env=env, timeout=120, check=False)
    assert done.returncode == 0, done.stderr[-2000:]
    log_text = (out / "main.log").read_text()
    for text in (log_text, done.stderr):  # stderr is a pipe here: the same lines reach it
        assert "zone E: PI-CONST dataset of 2016 up to 2016-01-02" in text
        assert "zone E: dataset ready, 50 transitions" in text
        assert "zone E: TD4-BC offline training: started (30 steps)" in text
        assert "zone E: TD4-BC offline training: done, 30 steps" in text
        lines = [line for line in text.splitlines() if "TD4-BC offline training: " in line and "/30 steps" in line]
        assert lines and all("steps/s" in line and "ETA" in line for line in lines)
        for step in ("TD4-BC through 2017", "PI-CONST through 2017", "TD4-BC-FTC fine-tuning through 2017"):
            assert f"zone E: {step}: started (100 steps)" in text and f"zone E: {step}: done, 100 steps" in text
    assert (out / "results.json").is_file() and (out / "td4bc_ftc_hvac_E.zip").is_file()


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_setup_logging_adds_stderr_only_when_not_a_terminal(tmp_path: Path) -> None:
    logger = logging.getLogger("sb3_offline.progress")
    saved = {name: (logging.getLogger(name).propagate, logging.getLogger(name).level) for name in main_job.LOGGERS}
    try:
        pipe, tty = io.StringIO(), _Tty()
        main_job.setup_logging(tmp_path, stderr=tty)
        logger.info("to the file only")
        main_job.setup_logging(tmp_path, stderr=pipe)  # replaces the handlers of the first call
        logger.info("to both")
        assert tty.getvalue() == ""
        assert "to both" in pipe.getvalue() and "to the file only" not in pipe.getvalue()
        text = (tmp_path / "main.log").read_text()
        assert "to the file only" in text and text.count("to both") == 1
    finally:
        for name in main_job.LOGGERS:
            for handler in list(logging.getLogger(name).handlers):
                if getattr(handler, "_sb3_offline_main", False):
                    logging.getLogger(name).removeHandler(handler)
                    handler.close()
            logging.getLogger(name).propagate, _ = saved[name]
            logging.getLogger(name).setLevel(saved[name][1])
