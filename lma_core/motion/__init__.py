"""Motion data: readers (BVH, AMASS npz, SMPL pose pickles, DeepMimic), retargeting to the SMPL
skeleton (``retarget``, ``alignment``, ``floor``), the motion library the trainers sample
(``library``), previews, and the default training set (``datasets``). Entry point: ``importer``."""
