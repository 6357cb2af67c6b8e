"""The symbolic-model cache of flexctrl.models.arm is bounded and has a public clear."""

from flexctrl.models.arm import arm_symbolic, clear_arm_symbolic_cache


def test_clearing_the_cache_rebuilds_the_structure():
    first = arm_symbolic((1, 1))
    assert arm_symbolic((1, 1)) is first  # cached
    clear_arm_symbolic_cache()
    assert arm_symbolic((1, 1)) is not first
