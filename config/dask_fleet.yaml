# Dask settings for `noise-shadow fleet-replay` on a cluster of your own: the LocalCluster uses the same
# (noise_shadow_ros/fleet.py: DASK_CONFIG, WORKER_ENV; test/test_fleet.py checks they agree).
# Point the scheduler's and every worker's Dask at it:
#   DASK_CONFIG=config/dask_fleet.yaml dask scheduler ...      DASK_CONFIG=config/dask_fleet.yaml dask worker ...
distributed:
  scheduler:
    # a worker is handed only the task it runs, so a worker that dies costs no other task an attempt
    worker-saturation: 1.0
  worker:
    # no statistical profiler (it samples the task's stack every 10 ms, taking the GIL from it), and the
    # nanny's memory poll every 1 s instead of 100 ms
    profile:
      enabled: false
    memory:
      monitor-interval: 1s
  admin:
    # the worker's process monitor and event-loop tick less often (500 ms and 20 ms by default)
    system-monitor:
      interval: 2s
    tick:
      interval: 200ms
  nanny:
    pre-spawn-environ:
      # one thread per pool: one task per worker process, as many processes as cores
      OMP_NUM_THREADS: 1
      OPENBLAS_NUM_THREADS: 1
      MKL_NUM_THREADS: 1
      NUMBA_NUM_THREADS: 1
      # Dask's default MALLOC_TRIM_THRESHOLD_ 65536 turns glibc's adaptive mmap threshold off and made a
      # 640x480 replay 2x slower; these keep frame-sized buffers in the heap (as fast as a plain process)
      MALLOC_TRIM_THRESHOLD_: 268435456
      MALLOC_MMAP_THRESHOLD_: 33554432
      # one malloc arena: a task runs in the worker's executor thread, whose own arena (64 MiB mmap'ed heaps,
      # unmapped whenever one empties) faulted a 640x480 frame's buffers in afresh: 117-560 minor faults a frame
      # against 4 in a main thread, and the first bag on a fresh thread 24.1 vs 19.3 ms CPU a frame
      MALLOC_ARENA_MAX: 1
