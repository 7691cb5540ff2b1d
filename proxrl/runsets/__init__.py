"""Run sets: resumable sets of training runs, the machinery of ``proxrl sweep`` and ``proxrl reproduce``.

The library's part. The research scripts that use it (the paper reproduction, the studies behind results/)
live in the repository's ``experiments/`` folder, which is not part of the package.
"""
