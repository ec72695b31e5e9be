"""The SMPL skeleton in every convention the project meets.

- :mod:`.smpl`: joint names and parents in SMPL and body order, neutral offsets, Y-up <-> Z-up.
- :mod:`.rotations`: the shared w-first quaternion / 6D / hinge utilities (torch, batched).
- :mod:`.fk`: forward kinematics, ``dof_pos`` <-> local rotations, the rest skeleton.
- :mod:`.smpl_model`: a user's SMPL model file (shape from betas, offsets, skinning).
- :mod:`.safe_pickle`: the restricted unpickler that reads SMPL ``.pkl`` files without running them.

Submodules are imported explicitly (``from lma_core.skeleton import fk``) so that importing the
package stays cheap (no torch) for callers that only need the name tables.
"""
