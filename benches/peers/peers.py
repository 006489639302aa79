#!/usr/bin/env python3
"""Same-work peers of the gustsweep CPU engine (issue 11): one fused NumPy GEMM per step over all
scenarios, and a JAX `vmap` of a `lax.scan`, on the plant exported by `sweep model --export`.

Both discretise the plant exactly as the engine does (engine/build.rs `discretise_plant`: zero-order
hold for the commands, first-order hold for the gust, so the input vector is
v = [u_ail, u_rud, w(t_k), w(t_k + dt)]), step the open loop of every scenario (1-cosine gust of
half-length H and amplitude U starting at t_gust) and keep the WRBM peaks relative to the value at
the gust start, as the engine does. With --engine-csv they check their peaks against the engine's
scenarios.csv (same grid) and print the ratio of scenario-steps per second engine / peer.

Work per run-step, dense: 2 n (n + m) + 2 p (n + m) flop (n states, m = 4 inputs, p outputs).

Usage: see benches/peers/README.md.
"""
import argparse
import json
import math
import os
import sys
import time


def parse_args():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--bundle", required=True, help="plant bundle from `sweep model --export`")
    ap.add_argument("--impl", choices=["numpy", "jax"], required=True)
    ap.add_argument("--precision", choices=["f64", "f32"], default="f64")
    ap.add_argument("--hgust", default="4..20:2048", help="a..b:n (the engine's grammar)")
    ap.add_argument("--amplitude", default="1..4:4")
    ap.add_argument("--dt", type=float, default=0.002)
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--t-gust", type=float, default=0.0)
    ap.add_argument("--engine-csv", help="the engine's scenarios.csv of the same grid")
    ap.add_argument("--engine-run-json", action="append", default=[],
                    help="an engine run.json (for the speed ratio; repeat for several engine runs)")
    ap.add_argument("--repeat", type=int, default=2, help="timed repetitions (best kept)")
    return ap.parse_args()


def grid(spec):
    if ".." in spec:
        a, rest = spec.split("..")
        b, n = (rest.split(":") + ["10"])[:2]
        a, b, n = float(a), float(b), int(n)
        return [a + (b - a) * i / (n - 1) for i in range(n)] if n > 1 else [a]
    return [float(v) for v in spec.split(",")]


def discretise(np, expm, a, b, d, dt):
    """Phi, G (n x 4: ZOH u_ail, u_rud; FOH gust at t_k and t_k + dt), D (p x 4)."""
    n = a.shape[0]
    bu, bw = b[:, 0:2], b[:, 2:3]
    # ZOH: expm([[A, Bu], [0, 0]] dt).
    m = np.zeros((n + 2, n + 2))
    m[:n, :n], m[:n, n:] = a, bu
    e = expm(m * dt)
    phi, gu = e[:n, :n], e[:n, n:]
    # FOH: expm([[A, Bw, 0], [0, 0, I/dt], [0, 0, 0]] dt) = [[Phi, G1, G2], ...].
    m = np.zeros((n + 2, n + 2))
    m[:n, :n], m[:n, n:n + 1], m[n, n + 1] = a, bw, 1.0 / dt
    e = expm(m * dt)
    g1, g2 = e[:n, n:n + 1], e[:n, n + 1:n + 2]
    g = np.hstack([gu, g1 - g2, g2])
    dd = np.zeros((d.shape[0], 4))
    dd[:, 0:3] = d
    return phi, g, dd


def load(np, expm, path, dt):
    bundle = json.load(open(path))
    plant = bundle["cases"][0]["plant"]
    order = ["u_ail", "u_rud", "w_gust"]
    cols = [plant["inputs"].index(name) for name in order]
    a = np.array(plant["a"], dtype=np.float64)
    b = np.array(plant["b"], dtype=np.float64)[:, cols]
    c = np.array(plant["c"], dtype=np.float64)
    d = np.array(plant["d"], dtype=np.float64)[:, cols]
    phi, g, dd = discretise(np, expm, a, b, d, dt)
    wrbm = plant["outputs"].index("wrbm")
    return phi, g, c, dd, wrbm, float(bundle["airspeed_mps"])


def scenarios(hs, amps):
    return [(h, u) for u in amps for h in hs]


def run_numpy(np, mats, scen, args, dtype):
    phi, g, c, d, wrbm, v_air = mats
    n, p, s = phi.shape[0], c.shape[0], len(scen)
    # M = [[C D]; [Phi G]] so that one product writes [y; x'] and x' is already the top of the next
    # step's operand [x'; v'] (double buffer, no copy).
    m = np.vstack([np.hstack([c, d]), np.hstack([phi, g])]).astype(dtype)
    h = np.array([sc[0] for sc in scen], dtype=np.float64)
    u = np.array([sc[1] for sc in scen], dtype=np.float64)
    steps = int(round(args.duration / args.dt)) + 1
    buf = [np.zeros((p + n + 4, s), dtype=dtype) for _ in range(2)]

    def gust(t):
        tt = t - args.t_gust
        w = 0.5 * u * (1.0 - np.cos(math.pi * v_air * tt / h))
        return np.where((tt >= 0.0) & (tt <= 2.0 * h / v_air), w, 0.0)

    k_gust = int(round(args.t_gust / args.dt))
    at_gust = np.zeros(s)
    pos = np.zeros(s)
    neg = np.zeros(s)
    cur = 0
    t0 = time.perf_counter()
    for k in range(steps):
        t = k * args.dt
        z = buf[cur][p:]
        z[n + 2] = gust(t)
        z[n + 3] = gust(t + args.dt)
        out = buf[1 - cur][: p + n]
        np.matmul(m, z, out=out)
        wr = out[wrbm].astype(np.float64)
        if k == k_gust:
            at_gust = wr.copy()
        if k >= k_gust:
            dlt = wr - at_gust
            np.maximum(pos, dlt, out=pos)
            np.maximum(neg, -dlt, out=neg)
        cur = 1 - cur
    wall = time.perf_counter() - t0
    return np.maximum(pos, neg), wall, steps


def run_jax(np, mats, scen, args, dtype):
    import jax
    import jax.numpy as jnp

    if dtype == np.float64:
        jax.config.update("jax_enable_x64", True)
    phi, g, c, d, wrbm, v_air = mats
    jd = jnp.float64 if dtype == np.float64 else jnp.float32
    phi_, g_, c_, d_ = (jnp.asarray(x, dtype=jd) for x in (phi, g, c, d))
    steps = int(round(args.duration / args.dt)) + 1
    k_gust = int(round(args.t_gust / args.dt))

    def gust(t, h, u):
        tt = t - args.t_gust
        w = 0.5 * u * (1.0 - jnp.cos(math.pi * v_air * tt / h))
        return jnp.where((tt >= 0.0) & (tt <= 2.0 * h / v_air), w, 0.0)

    def one(h, u):
        def step(carry, k):
            x, at, pos, neg = carry
            t = k * args.dt
            v = jnp.stack([0.0, 0.0, gust(t, h, u), gust(t + args.dt, h, u)]).astype(jd)
            y = c_ @ x + d_ @ v
            xn = phi_ @ x + g_ @ v
            wr = y[wrbm]
            at = jnp.where(k == k_gust, wr, at)
            dl = jnp.where(k >= k_gust, wr - at, 0.0)
            return (xn, at, jnp.maximum(pos, dl), jnp.maximum(neg, -dl)), None

        x0 = jnp.zeros(phi.shape[0], dtype=jd)
        z = jnp.zeros((), dtype=jd)
        (_, _, pos, neg), _ = jax.lax.scan(step, (x0, z, z, z), jnp.arange(steps))
        return jnp.maximum(pos, neg)

    f = jax.jit(jax.vmap(one))
    h = jnp.asarray([sc[0] for sc in scen], dtype=jd)
    u = jnp.asarray([sc[1] for sc in scen], dtype=jd)
    f(h, u).block_until_ready()  # compile (not timed)
    t0 = time.perf_counter()
    peaks = f(h, u).block_until_ready()
    wall = time.perf_counter() - t0
    return np.asarray(peaks, dtype=np.float64), wall, steps


def main():
    args = parse_args()
    import numpy as np
    from scipy.linalg import expm

    dtype = np.float64 if args.precision == "f64" else np.float32
    mats = load(np, expm, args.bundle, args.dt)
    scen = scenarios(grid(args.hgust), grid(args.amplitude))
    run = run_numpy if args.impl == "numpy" else run_jax
    best = None
    for _ in range(max(1, args.repeat)):
        peaks, wall, steps = run(np, mats, scen, args, dtype)
        if best is None or wall < best[1]:
            best = (peaks, wall, steps)
    peaks, wall, steps = best
    n, p = mats[0].shape[0], mats[2].shape[0]
    rate = len(scen) * steps / wall
    flop = 2 * n * (n + 4) + 2 * p * (n + 4)
    print(
        f"{args.impl} {args.precision}: {len(scen)} scenarios x {steps} steps in {wall:.2f} s = "
        f"{rate:.3e} scenario-steps/s ({rate * flop / 1e9:.1f} GFLOP/s dense), "
        f"threads {os.environ.get('OMP_NUM_THREADS', 'default')}"
    )
    if args.engine_csv:
        import csv

        rows = list(csv.DictReader(open(args.engine_csv)))
        rows = [r for r in rows if r["controller"] == "open-loop"]
        eng = {(round(float(r["hgust_m"]), 9), round(float(r["amplitude_mps"]), 9)): float(r["wrbm_peak_nm"]) for r in rows}
        worst = 0.0
        for (h, u), pk in zip(scen, peaks):
            e = eng.get((round(h, 9), round(u, 9)))
            if e is None:
                sys.exit(f"scenario H={h} U={u} not in {args.engine_csv}")
            worst = max(worst, abs(pk - e) / max(abs(e), 1e-300))
        tol = 1e-9 if args.precision == "f64" else 2e-3
        print(f"peaks against the engine: worst relative difference {worst:.2e} (tolerance {tol:g})")
        if worst > tol:
            sys.exit("peer and engine disagree: not the same work")
    for path in args.engine_run_json:
        info = json.load(open(path))
        print(f"engine/peer speed ratio: {info['scenario_steps_per_s'] / rate:.2f} "
              f"(engine {info['scenario_steps_per_s']:.3e} scenario-steps/s, {info['precision']}, "
              f"{info['threads']} threads, {path})")


if __name__ == "__main__":
    main()
