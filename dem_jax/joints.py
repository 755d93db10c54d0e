"""Creating and counting Delenne solid joints: :func:`create_joints`, :func:`intact`,
:func:`intact_mask`, :func:`joint_pairs` (``dj.joints``). Their home is the joint's own
module, :mod:`dem_jax.laws.joint`, with the law and its registry row."""

from .laws.joint import create_joints, intact, intact_mask, joint_pairs

__all__ = ["create_joints", "intact", "intact_mask", "joint_pairs"]
