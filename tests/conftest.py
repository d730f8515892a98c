"""Shared fixtures: the FMUs are built once per test session into a temporary folder."""

import json

import numpy as np
import pytest


def make_designs(folder):
    """Two small stable pre-filter designs (a real design comes from issue 5's pipeline):
    SCARA with D != 0 on the diagonal (feedthrough), crane with D = 0 (none)."""
    rng = np.random.default_rng(8)
    designs = []
    for system, n_ch, n_x, with_d in (("scara", 4, 6, True), ("crane", 2, 3, False)):
        A = -np.diag(rng.uniform(0.5, 3.0, n_x)) + 0.1 * rng.normal(size=(n_x, n_x))
        B = rng.normal(size=(n_x, n_ch))
        C = rng.normal(size=(n_ch, n_x))
        D = np.diag(rng.uniform(0.1, 0.5, n_ch)) if with_d else np.zeros((n_ch, n_ch))
        path = folder / f"{system}.json"
        path.write_text(json.dumps({"system": system, "K": {"A": A.tolist(), "B": B.tolist(),
                                                            "C": C.tolist(), "D": D.tolist()}}))
        designs.append(path)
    return designs


@pytest.fixture(scope="session")
def fmu_dir(tmp_path_factory):
    from fmus.build import build_all

    root = tmp_path_factory.mktemp("fmus")
    build_all(root, make_designs(root))
    return root
