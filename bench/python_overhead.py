"""Python side of bench/python_overhead.sh: per-sample time of
flawforge.Recipe.sample over a recipe (one thread, like the C++ peer
sample_bench), and of Recipe.generate on one thread (like the CLI's
`generate --threads 1`). Prints medians in ms per sample.

    PYTHONPATH=build/python python3 bench/python_overhead.py RECIPE OUT [samples] [reps]
"""

import os
import shutil
import statistics
import sys
import time

import flawforge


def main():
    recipe_path, out = sys.argv[1], sys.argv[2]
    samples = int(sys.argv[3]) if len(sys.argv) > 3 else 20
    reps = int(sys.argv[4]) if len(sys.argv) > 4 else 5
    r = flawforge.Recipe(recipe_path)
    r.sample(0)
    per = []
    for rep in range(reps):
        t0 = time.perf_counter()
        for k in range(samples):
            r.sample((rep * samples + k) % r.count)
        per.append(1e3 * (time.perf_counter() - t0) / samples)
    print(f"Python sample: median {statistics.median(per):.3f} ms/sample "
          f"({reps} reps x {samples}; min {min(per):.3f}, max {max(per):.3f})")
    gen = []
    for rep in range(reps):
        shutil.rmtree(out, ignore_errors=True)
        t0 = time.perf_counter()
        r.generate(out, count=samples, threads=1)
        gen.append(1e3 * (time.perf_counter() - t0) / samples)
    shutil.rmtree(out, ignore_errors=True)
    print(f"Python generate --threads 1: median {statistics.median(gen):.3f} ms/sample "
          f"({reps} runs x {samples})")


if __name__ == "__main__":
    main()
