"""``python -m stmcts.planners.core``: compile the search (or load it from Numba's cache) once,
as ``make`` does after an install; the driver is :func:`stmcts.warmup.warm_up`."""

from stmcts.warmup import main

main()
