"""The per-texel fit's run of `brdf-fit bench`: texels per second of a synthetic capture."""

from __future__ import annotations

from cli import main
from fitting.texels import TexelOptions
from studies.bench_texels import run_texel_bench, texel_line


def test_texel_bench_fits_every_texel_and_counts_texels_per_second():
    record = run_texel_bench(8, 16, options=TexelOptions(compile="quick"))
    assert record.samples == 8 * 8 * 16 and record.converged == 64
    assert record.max_error < 1e-4 and record.texels_per_s > 0
    row = record.to_record()
    assert row["texels_per_s"] == record.texels_per_s
    assert "texels/s" in texel_line(record)


def test_bench_texels_out_of_range_exits_2_at_once(capsys):
    assert main(["bench", "--texels", "2"]) == 2
    assert "--texels must be 0 or 4 to 4096" in capsys.readouterr().err
