"""Every reader, on seeded mutations of a well-formed file: a result or a gaitfit error, nothing else.

A few cases per reader here (about 40 s in all); ``bench/bench_fuzz.py`` runs thousands and counts.
Native crashes cannot happen in-process for C3D (read in a child, tests/io/test_c3d_crash.py); the
bench runs every reader in a child of its own and counts crashes too.
"""

from __future__ import annotations

import pytest
from conftest import built_once, shared_data_path
from fuzz_readers import build_seeds, readers, run_cases

CASES = 25


@pytest.fixture(scope="module")
def seeds(tmp_path_factory):
    return built_once(tmp_path_factory, "fuzz-seeds", lambda root: build_seeds(root, shared_data_path()))


@pytest.mark.parametrize("reader", readers(), ids=lambda r: r.name)
def test_a_mutated_file_gives_a_result_or_a_gaitfit_error(reader, seeds, tmp_path):
    if reader.shared and not (seeds / reader.seed).exists():
        pytest.skip(f"{reader.seed}: not in the shared real data at {shared_data_path()}")
    reader.read(seeds / reader.seed / reader.target if reader.target else seeds / reader.seed)  # seed: fine
    tally = run_cases(reader, seeds, tmp_path, range(CASES))
    assert tally.other == 0, tally.examples
    assert tally.results + tally.gaitfit_errors == CASES
