"""The acceleration spectrum by parts (Bluestein's chirp, four-step FFT over a matrix in a
file) against numpy's FFT of the whole signal, and ``spectrum`` through both."""
from __future__ import annotations

import json
import os
import resource
import signal
import subprocess
import sys

import numpy as np
import pytest

from motion.spectrum import (amplitude_spectrum, amplitudes_by_parts, bin_frequencies,
                             chirp_transform, convolution_shape, fft_four_step,
                             ifft_four_step, threshold_frequency,
                             threshold_frequency_by_parts)
from snapcnc import spectrum_files
from snapcnc.cli import main
from snapcnc.spectrum_files import FileMatrix
from tests.conftest import EXAMPLES
from tests.conftest import snapcnc as snapcnc_cli

LENGTHS = [1, 2, 3, 7, 64, 1000, 1009, 4096, 65537]  # 1009 and 65537 are primes


@pytest.mark.parametrize("shape", [(1, 2), (4, 8), (32, 64), (64, 64)])
def test_four_step_fft_is_numpy_fft_in_transposed_order(shape):
    r, c = shape
    x = np.random.default_rng(r * c).standard_normal(r * c) * (1 + 1j)
    m = x.reshape(r, c).copy()
    fft_four_step(m, shape, block=37)
    assert np.allclose(m.T.reshape(-1), np.fft.fft(x), rtol=0, atol=1e-12 * r * c)
    ifft_four_step(m, shape, block=37)
    assert np.allclose(m.reshape(-1), x, rtol=0, atol=1e-13)


@pytest.mark.parametrize("n", LENGTHS)
def test_amplitudes_by_parts_are_the_whole_signal_fft(n):
    x = np.random.default_rng(n).standard_normal(n) + 0.3
    shape = convolution_shape(n)
    assert shape[0] * shape[1] >= 2 * n - 1
    work, kernel = np.zeros(shape, complex), np.zeros(shape, complex)
    chirp_transform(n, kernel, block=97)
    amps = np.concatenate(list(amplitudes_by_parts(lambda i0, i1: x[i0:i1], n, work, kernel,
                                                   block=97)))
    freqs, ref = amplitude_spectrum(x, 1000.0)
    assert amps.shape == ref.shape
    assert np.max(np.abs(amps - ref)) <= 1e-12 * ref.max()
    assert np.array_equal(bin_frequencies(np.arange(ref.size), n, 1000.0), freqs)


def test_threshold_by_parts_is_the_threshold_of_the_whole():
    rng = np.random.default_rng(7)
    cases = [rng.random(500) * np.exp(-np.arange(500) / 60.0),  # a decaying spectrum
             np.zeros(300),  # nothing above
             np.r_[np.zeros(99), 1.0],  # only the last bin above
             np.r_[1.0, np.zeros(99)]]  # only the first
    for amps in cases:
        n = 2 * (amps.size - 1)
        freqs = bin_frequencies(np.arange(amps.size), n, 1000.0)
        want = threshold_frequency(freqs, amps, 0.05)
        for block in (1, 7, 64, 10_000):
            got = threshold_frequency_by_parts(lambda i0, i1: amps[i0:i1], amps.size, n,
                                               1000.0, 0.05, block)
            assert got == want


def test_a_file_matrix_reads_and_writes_what_an_array_does(tmp_path):
    moved = []
    m, ref = FileMatrix(tmp_path / "m.c128", (6, 10), moved.append), np.zeros((6, 10), complex)
    rng = np.random.default_rng(3)
    for key in [np.s_[0:6], np.s_[2:4], np.s_[:, 3:7], np.s_[1:5, 0:10], np.s_[:, 9:10]]:
        values = rng.standard_normal(ref[key].shape) + 1j
        m[key] = values
        ref[key] = values
        assert np.array_equal(m[0:6], ref) and np.array_equal(m[:, 2:5], ref[:, 2:5])
    m.close()
    assert sum(moved) > 0


def _spectrum(program, out, *extra):
    """``snapcnc spectrum`` in this process (so the in-core limit can be lowered)."""
    return main(["spectrum", str(program), "--out", str(out), "--json", *extra])


def test_spectrum_by_parts_gives_what_the_fft_in_memory_gives(tmp_path, monkeypatch, capsys):
    program = EXAMPLES / "pocket.ngc"
    assert _spectrum(program, tmp_path / "whole.csv") == 0
    whole = json.loads(capsys.readouterr().out)
    monkeypatch.setattr(spectrum_files, "IN_CORE", 0)
    monkeypatch.setattr(spectrum_files, "BLOCK", 5000)
    axes_by_parts = []

    def by_parts(*args, **kwargs):
        axes_by_parts.append(args[1])
        return amplitudes_by_parts(*args, **kwargs)
    monkeypatch.setattr(spectrum_files, "amplitudes_by_parts", by_parts)
    assert _spectrum(program, tmp_path / "parts.csv") == 0
    assert len(axes_by_parts) == 3  # each axis went by parts
    parts = json.loads(capsys.readouterr().out)
    a = np.loadtxt(tmp_path / "whole.csv", delimiter=",", skiprows=1)
    b = np.loadtxt(tmp_path / "parts.csv", delimiter=",", skiprows=1)
    assert a.shape == b.shape and a.shape[0] > 1000
    assert np.array_equal(a[:, 0], b[:, 0])
    assert np.max(np.abs(a[:, 1:] - b[:, 1:])) <= 1e-12 * np.abs(a[:, 1:]).max()
    assert (tmp_path / "whole.csv").read_text().splitlines()[0] == "f,x,y,z"
    for ax in "xyz":
        assert parts["axes"][ax] == pytest.approx(whole["axes"][ax], rel=1e-9, abs=1e-9)
    assert any(whole["axes"][ax]["crossing"] > 0 for ax in "xyz")


def test_a_full_disk_is_said_not_a_traceback(tmp_path):
    """Files limited to 1 MB (RLIMIT_FSIZE: a write past it fails as on a full disk):
    spectrum says where its temporary files are and what to do; nothing is left."""
    from benchmarks.scale import wandering_program
    from tests.conftest import ROOT
    program, tmp = tmp_path / "long.ngc", tmp_path / "tmp"
    program.write_text(wandering_program(3000))  # about 2 MB of samples per axis
    tmp.mkdir()

    def small_files() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # (the write fails with EFBIG)
        resource.setrlimit(resource.RLIMIT_FSIZE, (1 << 20, 1 << 20))
    res = subprocess.run([sys.executable, "-m", "snapcnc", "spectrum", str(program)],
                         cwd=ROOT, capture_output=True, text=True, timeout=300,
                         preexec_fn=small_files, env={**os.environ, "TMPDIR": str(tmp)})
    assert res.returncode == 1, res.stderr
    assert res.stderr.startswith("snapcnc spectrum: [Errno 27] File too large")
    assert "set TMPDIR to a larger disk" in res.stderr and "Traceback" not in res.stderr
    assert list(tmp.iterdir()) == []


def test_an_out_file_that_cannot_be_written_is_said(tmp_path):
    res = snapcnc_cli("spectrum", str(EXAMPLES / "square.ngc"), "--out",
                      str(tmp_path / "no" / "such" / "dir.csv"))
    assert res.returncode == 1 and "No such file or directory" in res.stderr
    assert "Traceback" not in res.stderr
