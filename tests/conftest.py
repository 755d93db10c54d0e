import jax
import pytest

jax.config.update("jax_enable_x64", True)

# Tests of files that other work owns, above ~5 s of CPU each (long rollouts, their
# gradients): marked ``slow`` here, by test function (every parametrised case), so that
# ``make test-fast`` (-m "not slow") stays short. A @pytest.mark.slow in the file does the same.
SLOW_ELSEWHERE = {
    "test_joints.py": {"test_gradient_of_a_bonded_rollout",
                       "test_joints_survive_rebuilds_and_do_not_depend_on_their_frequency",
                       "test_cantilever_under_gravity_bends_down_and_stays_intact"},
    # test_native_matches_jax (six law sets) stays in the fast tier as the agreement check
    "test_native.py": {"test_native_overflow_recovered", "test_native_periodic_two_species",
                       "test_native_cohesion_matches_jax"},
}


# The contract test (tests/test_contract.py) compiles one JAX step per law combination,
# geometry and precision (265 cases, ~4 min: the stages run op by op): the fast tier keeps
# one combination in eight on the 'mixed' geometry (both precisions) and its whole runs;
# `make test` runs them all.
FAST_CONTRACT_STRIDE = 8


def _contract_slow(item):
    cs = getattr(item, "callspec", None)
    if item.path.name != "test_contract.py" or cs is None or "combo" not in cs.params:
        return False
    import test_contract
    k = test_contract.COMBOS.index(cs.params["combo"])
    return cs.params.get("geometry") != "mixed" or k % FAST_CONTRACT_STRIDE != 0


@pytest.hookimpl(tryfirst=True)  # before -m deselects
def pytest_collection_modifyitems(config, items):
    for item in items:
        if (getattr(item, "originalname", item.name) in SLOW_ELSEWHERE.get(item.path.name, ())
                or _contract_slow(item)):
            item.add_marker(pytest.mark.slow)
    # longest files first, so that `make test`'s parallel workers (one file each at a time,
    # pytest-xdist --dist loadfile) do not end on one long file; order within a file kept
    rank = {name: k for k, name in enumerate(LONG_FILES)}
    order = {id(it): k for k, it in enumerate(items)}
    items.sort(key=lambda it: (rank.get(it.path.name, len(rank)), order[id(it)]))


# the files that take longest in `make test` (minutes each), longest first
LONG_FILES = ("test_contract.py", "test_calibration_grad.py", "test_native.py",
              "test_direct_shear.py", "test_calibration_sweep.py", "test_notebooks.py",
              "test_casagrande.py", "test_compression.py", "test_traffic.py", "test_hopper.py",
              "test_physics.py", "test_joints.py", "test_wet_scenes.py", "test_native_liquid.py",
              "test_native_walls.py", "test_restitution.py", "test_calibration_fit.py")


# Every XLA:CPU executable keeps memory mappings while JAX's caches hold it; a suite of
# ~1000 tests compiling hundreds of distinct scenes (the contract test alone compiles one
# step per law combination and precision, ~300 mappings each) reaches the kernel's
# vm.max_map_count (65530 by default) and the next compilation segfaults. Drop the caches
# when a test leaves the process above a safe share of that limit (costs recompiling
# what later tests reuse, only then).
def _map_count():
    try:
        with open("/proc/self/maps", "rb") as f:
            return sum(1 for _ in f)
    except OSError:  # not Linux
        return 0


def _map_limit():
    try:
        with open("/proc/sys/vm/max_map_count") as f:
            return int(f.read())
    except (OSError, ValueError):
        return 65530


_MAPS_HIGH = int(0.5 * _map_limit())


@pytest.fixture(autouse=True)
def _bounded_memory_mappings():
    yield
    if _map_count() > _MAPS_HIGH:
        import gc
        jax.clear_caches()
        gc.collect()
