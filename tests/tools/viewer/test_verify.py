"""formation.tools.viewer.verify: ``rerun rrd verify`` accepts recordings and rejects broken files."""

from __future__ import annotations

import pytest

from formation.tools.viewer.verify import VerifyError, verify
from tests.tools.viewer._helpers import make_run_dir


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    return make_run_dir(tmp_path_factory.mktemp("run"))


def test_verify_accepts_a_recording(run_dir):
    verify(run_dir / "recording.rrd")
    verify(run_dir)


def test_verify_rejects_truncated_and_garbage_files(run_dir, tmp_path):
    data = (run_dir / "recording.rrd").read_bytes()
    bad = {
        "truncated.rrd": data[: len(data) // 2],
        "garbage.rrd": bytes(range(256)) * 20,
        "text.rrd": b"not a recording\n",
        "empty.rrd": b"",
    }
    for name, content in bad.items():
        path = tmp_path / name
        path.write_bytes(content)
        with pytest.raises(VerifyError):
            verify(path)
