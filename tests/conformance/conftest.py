"""Third-party hosts: a missing host fails the run, unless it is named in VARLOAD_SKIP_HOSTS
(comma-separated, e.g. VARLOAD_SKIP_HOSTS=libcosim), which skips with that reason, loudly."""

import importlib
import os

import pytest


def require_host(name: str, module: str):
    skipped = {h.strip() for h in os.environ.get("VARLOAD_SKIP_HOSTS", "").split(",") if h.strip()}
    try:
        return importlib.import_module(module)
    except (ImportError, OSError) as err:  # OSError: a host's own shared library is missing
        if isinstance(err, OSError) and "libtbb" in str(err):
            err = OSError(f"{err}; ecos needs Debian's libtbb12 (apt-get install -y libtbb12)")
        if name in skipped:
            pytest.skip(f"host {name} not installed ({err}); skipped because VARLOAD_SKIP_HOSTS names it")
        pytest.fail(f"host {name} is missing ({err}): pip install '.[test]' installs it; "
                    f"set VARLOAD_SKIP_HOSTS={name} to skip it on purpose", pytrace=False)
