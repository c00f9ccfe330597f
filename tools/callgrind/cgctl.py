"""callgrind client requests (no-ops outside valgrind) and named parts: ``part(label)`` returns
``run(f, *a)``, which calls f(*a) inside trampoline cgpart_NN (one per label); callgrind's
inclusive cost of cgpart_NN is that part's cost (``parse_cg.py`` subtracts the no-op part)."""
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import cgx  # noqa: E402  (built by README.md's command)

start, stop = cgx.start, cgx.stop
_labels: dict = {}


def part(label):
    """run(f, *a): f(*a) inside the trampoline of ``label``."""
    i = _labels.setdefault(label, len(_labels))
    tramp = getattr(cgx, f"part_{i:02d}")

    def run(f, *a):
        return tramp(lambda: f(*a))
    return run


def labels():
    """{cgpart_NN: label} for parse_cg.py."""
    return {f"cgpart_{i:02d}": lab for lab, i in _labels.items()}
