"""Map a function over work items on a pool of fresh worker processes, keeping every result.

Used by dataset generation, relabelling, the normalisers' route store and the studies: spawned
interpreters (no inherited OMPL or thread state), workers replaced now and then, and a stop
(Ctrl-C, SIGTERM, a failed item) that ends the workers at once while the accepted results stay.
"""
from __future__ import annotations

import multiprocessing as mp

TASKS_PER_WORKER = 25  # items a pool worker process runs before it is replaced


def pool_map(fn, todo, workers, accept) -> None:
    """``accept(fn(item))`` for every item, in any order, on a pool of ``workers`` processes."""
    ctx = mp.get_context("spawn")  # fresh interpreters: no inherited OMPL or thread state
    # fresh worker processes now and then: OMPL's Python bindings keep some memory of every
    # planner a process made, which adds up over hundreds of workspaces
    pool = ctx.Pool(workers, maxtasksperchild=TASKS_PER_WORKER)
    try:
        results = pool.imap_unordered(fn, todo)
        while True:
            # wake every second: a SIGTERM that the kernel hands to one of the pool's threads
            # only sets a flag, which the main thread acts on when it runs Python again
            try:
                unit = results.next(timeout=1.0)
            except mp.TimeoutError:
                continue
            except StopIteration:
                break
            accept(unit)
    except BaseException:
        # Ctrl-C or a failed unit: stop the workers now (concurrent.futures would run the whole
        # queue first); accepted units are kept and a rerun redoes only the rest
        pool.terminate()
        raise
    else:
        pool.close()
    finally:
        pool.join()
