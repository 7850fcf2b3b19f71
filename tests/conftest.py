import os

from hypothesis import HealthCheck, settings

# Virtual-time tests are exact, so no wall-clock deadline; CI runs the same examples count.
settings.register_profile("default", deadline=None, max_examples=60, suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("thorough", deadline=None, max_examples=500, suppress_health_check=[HealthCheck.too_slow])
# `make mutate`: fewer, derandomized examples, so a mutant is killed or not the same way every run
settings.register_profile(
    "mutate", deadline=None, max_examples=30, derandomize=True, suppress_health_check=[HealthCheck.too_slow]
)
# `HYPOTHESIS_PROFILE=campaign`: a long search (docs/DEVELOPING.md): many more examples, no deadline
settings.register_profile(
    "campaign",
    deadline=None,
    max_examples=5000,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.filter_too_much],
)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "default"))

# `pytest -n 2 --dist loadgroup`: the tests that range against a pty in wall time (a 65 ms window
# with a few ms of margin) share one xdist group, so two of them never compete for the cores
REALTIME_MODULES = {
    "test_serial_pty.py",
    "test_serial_shim.py",
    "test_shim_hardening.py",
    "test_shim_exec.py",
    "test_mapper_run.py",
    "test_fuzz_cli.py",
}


def pytest_collection_modifyitems(config, items):
    import pytest

    for item in items:
        if item.path.name in REALTIME_MODULES:
            item.add_marker(pytest.mark.xdist_group("realtime"))
