#!/usr/bin/env python3
"""The reference minimum time T* of rest-to-rest legs, by direct collocation.

    scripts/min-time-ref.sh legs.json [--out ratios.json] [--nodes N] [--lag-nodes N] [--pick NAMES] [--check] [--reuse OLD] [--jobs N]

`legs.json` is what `cabletwin experiment min_time --json` prints: the robot
of each group (`pulleys`, `m1`, `m2`, `l`, `g`, `force_min`, `force_max`,
`margin`, `top`) and its legs (`from`, `to` of the reflector, `carried` kg,
`duration_s`: the planner's T). For each leg this solves, with CasADi and
IPOPT, the least time T* in which the robot's model goes from rest at
`from` to rest at `to`:

- the model: the connection point (mass m1) pulled by the three cable forces
  along its unit vectors to the pulleys, the reflector (m2 plus what it
  carries) on a massless rod of length l, a spherical pendulum about the
  connection point (angles theta about y, phi about the rotated x), gravity
  along -z: 5 degrees of freedom, the Lagrange equations built symbolically;
- the inputs: the three cable forces, each in [force_min + margin,
  force_max - margin] at every node (the planner's bound, without the
  drives' lag);
- the workspace: the connection point at least 5 cm below the lowest pulley;
- at rest at both ends: the reflector hanging still at `from` and `to`;
- Hermite-Simpson collocation on N intervals (states and forces at the
  nodes and the midpoints), T free, minimised; started from the planner's
  leg (T, a straight line, the forces that hold the robot).

Three optima a leg, each a lower bound of the next: T* (solve_leg: the path
free, the forces allowed to step), T*_line (solve_line: the reflector on the
leg's straight segment, as the planner keeps it, the forces still allowed to
step) and T*_lag (solve_line_lag: on the segment with the drives as the
plant has them, a first-order lag of the robot's `force_lag_s`, the
commanded and the applied forces both within the bounds, the forces at the
hanging equilibrium at both ends). T*_lag is the reference of the same leg:
every bound it keeps the planner keeps too.

Writes, per leg, T, the three optima and T over each (and IPOPT's status);
exits non-zero when a segment's solve fails (the free path's may: counted as
unsolved), and with --check also when a leg is shorter than an optimum (less
0.5 %, the collocation's own error: the planner would have broken a bound
the solver keeps) or T/T*_lag exceeds TARGET. Only the local venv's casadi
is used (scripts/min-time-ref.sh).
"""
import argparse
import concurrent.futures
import json
import os
import math
import sys
import time

import casadi as ca
import numpy as np

# T/T* the planner's legs must keep to (issue 36: 1.10, stretch 1.05).
TARGET = 1.10


def model(robot, carried):
    """x' = f(x, u) of the 10-state model, as a CasADi function."""
    m1 = robot["m1"]
    m2 = robot["m2"] + carried
    l, g = robot["l"], robot["g"]
    P = [ca.DM(p) for p in robot["pulleys"]]
    q = ca.SX.sym("q", 5)  # c (3), theta, phi
    qd = ca.SX.sym("qd", 5)
    u = ca.SX.sym("u", 3)
    c = q[0:3]
    th, ph = q[3], q[4]
    # Rod direction from the connection point to the reflector: straight
    # down at theta = phi = 0.
    d = ca.vertcat(ca.sin(th) * ca.cos(ph), -ca.sin(ph), -ca.cos(th) * ca.cos(ph))
    y = c + l * d
    Jy = ca.jacobian(y, q)
    Jc = ca.horzcat(ca.SX.eye(3), ca.SX.zeros(3, 2))
    M = m1 * Jc.T @ Jc + m2 * Jy.T @ Jy
    dJy_qd = ca.jacobian(Jy @ qd, q) @ qd
    ez = ca.DM([0, 0, 1])
    F = ca.SX.zeros(3)
    for i in range(3):
        e = P[i] - c
        F += u[i] * e / ca.norm_2(e)
    rhs = Jc.T @ (F - m1 * g * ez) - Jy.T @ (m2 * (dJy_qd + g * ez))
    qdd = ca.solve(M, rhs)
    x = ca.vertcat(q, qd)
    return ca.Function("f", [x, u], [ca.vertcat(qd, qdd)]), ca.Function("y", [x], [y])


def hold_forces(robot, c, mass):
    """The cable forces that hold `mass` still at the connection point `c`."""
    U = np.array([(np.array(p) - c) / np.linalg.norm(np.array(p) - c) for p in robot["pulleys"]]).T
    return np.linalg.solve(U, np.array([0.0, 0.0, mass * robot["g"]]))


def solve_leg(robot, leg, nodes):
    carried = leg.get("carried", 0.0)
    f, yof = model(robot, carried)
    l = robot["l"]
    y0, y1 = np.array(leg["from"]), np.array(leg["to"])
    c0, c1 = y0 + [0, 0, l], y1 + [0, 0, l]
    lo = robot["force_min"] + robot["margin"]
    hi = robot["force_max"] - robot["margin"]
    mass = robot["m1"] + robot["m2"] + carried
    opti = ca.Opti()
    N = nodes
    X = opti.variable(10, N + 1)
    Xm = opti.variable(10, N)
    U = opti.variable(3, N + 1)
    Um = opti.variable(3, N)
    T = opti.variable()
    h = T / N
    for k in range(N):
        fk = f(X[:, k], U[:, k])
        fk1 = f(X[:, k + 1], U[:, k + 1])
        fm = f(Xm[:, k], Um[:, k])
        opti.subject_to(Xm[:, k] == 0.5 * (X[:, k] + X[:, k + 1]) + h / 8 * (fk - fk1))
        opti.subject_to(X[:, k + 1] == X[:, k] + h / 6 * (fk + 4 * fm + fk1))
    opti.subject_to(opti.bounded(lo, ca.vec(U), hi))
    opti.subject_to(opti.bounded(lo, ca.vec(Um), hi))
    top = robot["top"] - 0.05
    opti.subject_to(X[2, :] <= top)
    opti.subject_to(Xm[2, :] <= top)
    opti.subject_to(X[:, 0] == np.concatenate([c0, [0, 0], np.zeros(5)]))
    opti.subject_to(X[:, N] == np.concatenate([c1, [0, 0], np.zeros(5)]))
    opti.subject_to(opti.bounded(1e-3, T, 60.0))
    opti.minimize(T)
    # Start: the planner's T, a straight line, the holding forces.
    t_guess = leg.get("duration_s", 1.0)
    s = np.linspace(0.0, 1.0, N + 1)
    sm = 0.5 * (s[:-1] + s[1:])
    for S, V in [(s, X), (sm, Xm)]:
        smooth = 3 * S**2 - 2 * S**3
        pos = c0[:, None] + (c1 - c0)[:, None] * smooth[None, :]
        opti.set_initial(V[0:3, :], pos)
        opti.set_initial(V[3:10, :], 0.0)
    fh = hold_forces(robot, c0, mass)
    opti.set_initial(U, np.tile(fh[:, None], (1, N + 1)))
    opti.set_initial(Um, np.tile(fh[:, None], (1, N)))
    opti.set_initial(T, t_guess)
    opti.solver(
        "ipopt",
        {"print_time": False},
        {"print_level": 0, "max_iter": 3000, "tol": 1e-9, "acceptable_tol": 1e-7, "sb": "yes"},
    )
    try:
        sol = opti.solve()
        status = sol.stats()["return_status"]
        t_star = float(sol.value(T))
    except RuntimeError:
        status = opti.stats()["return_status"]
        t_star = float(opti.debug.value(T))
    return t_star, status


def solve_line(robot, leg, nodes):
    """T* with the reflector on the straight segment, as the planner's legs
    are: the same model in its flat coordinates. Along y = from + s u the
    pendulum is fixed by the reflector's motion (the rod along
    w = s2 u + g e_z, the connection point c = y + l w/|w|), and the cable
    forces are those that give m1 the acceleration of c (through the jerk s3
    and the snap s4) and the reflector s2 u; at rest at both ends means
    s1 = s2 = s3 = 0 there. States (s, s1, s2, s3: the derivatives), the
    snap s4 the control (Hermite-Simpson, at the nodes and midpoints), the
    forces bounded and the connection point below the pulleys at every node
    and midpoint."""
    carried = leg.get("carried", 0.0)
    m1 = robot["m1"]
    m2 = robot["m2"] + carried
    l, g = robot["l"], robot["g"]
    y0, y1 = np.array(leg["from"]), np.array(leg["to"])
    dist = float(np.linalg.norm(y1 - y0))
    u = (y1 - y0) / dist
    lo = robot["force_min"] + robot["margin"]
    hi = robot["force_max"] - robot["margin"]
    x = ca.SX.sym("x", 4)
    snap = ca.SX.sym("snap")
    w = ca.SX.sym("w", 3)
    n = w / ca.norm_2(w)
    wd = x[3] * ca.DM(u)
    wdd = snap * ca.DM(u)
    nd = ca.jtimes(n, w, wd)
    ndd = ca.jtimes(nd, w, wd) + ca.jtimes(n, w, wdd)
    ez = ca.DM([0, 0, 1])
    acc = x[2] * ca.DM(u)
    wv = acc + g * ez
    ndd = ca.substitute(ndd, w, wv)
    nv = ca.substitute(n, w, wv)
    y = ca.DM(y0) + x[0] * ca.DM(u)
    c = y + l * nv
    cdd = acc + l * ndd
    total = m1 * (cdd + g * ez) + m2 * (acc + g * ez)
    U = ca.horzcat(*[(ca.DM(p) - c) / ca.norm_2(ca.DM(p) - c) for p in robot["pulleys"]])
    forces = ca.solve(U, total)
    F = ca.Function("F", [x, snap], [forces, c[2]])
    f = ca.Function("f", [x, snap], [ca.vertcat(x[1], x[2], x[3], snap)])
    opti = ca.Opti()
    N = nodes
    X = opti.variable(4, N + 1)
    Xm = opti.variable(4, N)
    S = opti.variable(1, N + 1)
    Sm = opti.variable(1, N)
    T = opti.variable()
    h = T / N
    top = robot["top"] - 0.05
    for k in range(N):
        fk, fk1, fm = f(X[:, k], S[k]), f(X[:, k + 1], S[k + 1]), f(Xm[:, k], Sm[k])
        opti.subject_to(Xm[:, k] == 0.5 * (X[:, k] + X[:, k + 1]) + h / 8 * (fk - fk1))
        opti.subject_to(X[:, k + 1] == X[:, k] + h / 6 * (fk + 4 * fm + fk1))
    for V, Sv, n_ in [(X, S, N + 1), (Xm, Sm, N)]:
        for k in range(n_):
            fo, cz = F(V[:, k], Sv[k])
            opti.subject_to(opti.bounded(lo, fo, hi))
            opti.subject_to(cz <= top)
    opti.subject_to(X[:, 0] == 0)
    opti.subject_to(X[:, N] == ca.DM([dist, 0, 0, 0]))
    opti.subject_to(opti.bounded(1e-3, T, 60.0))
    opti.minimize(T)
    t_guess = leg.get("duration_s", 1.0)
    for V, tau in [(X, np.linspace(0, 1, N + 1)), (Xm, (np.arange(N) + 0.5) / N)]:
        # The septic smoothstep and its derivatives over the planner's T.
        sh = [35 * tau**4 - 84 * tau**5 + 70 * tau**6 - 20 * tau**7,
              (140 * tau**3 - 420 * tau**4 + 420 * tau**5 - 140 * tau**6) / t_guess,
              (420 * tau**2 - 1680 * tau**3 + 2100 * tau**4 - 840 * tau**5) / t_guess**2,
              (840 * tau - 5040 * tau**2 + 8400 * tau**3 - 4200 * tau**4) / t_guess**3]
        for i in range(4):
            opti.set_initial(V[i, :], dist * sh[i])
    opti.set_initial(T, t_guess)
    opti.solver(
        "ipopt",
        {"print_time": False},
        {"print_level": 0, "max_iter": 3000, "tol": 1e-9, "acceptable_tol": 1e-7, "sb": "yes"},
    )
    try:
        sol = opti.solve()
        return float(sol.value(T)), sol.stats()["return_status"]
    except RuntimeError:
        return float(opti.debug.value(T)), opti.stats()["return_status"]


def solve_line_lag(robot, leg, nodes, guess=None):
    """T*_lag: the least time along the straight segment with the drives as
    the plant has them, a first-order lag of `force_lag_s` (tau): the force
    F follows the commanded u as tau F' = u - F. In the flat coordinates of
    solve_line the force F is the one the motion needs, a function of
    (s, s2, s3, s4), so the snap s4 becomes a state and the crackle s5 the
    control, and the command is u = F + tau F' (F' through s5). Both F and u
    within [force_min + margin, force_max - margin] at every node and
    midpoint; rest to rest with the forces at the hanging equilibrium at
    both ends (s1 = s2 = s3 = s4 = 0). This is the bound the planner keeps
    (its check of F and of F + tau dF/dt), so T/T*_lag measures the
    planner's shapes alone."""
    carried = leg.get("carried", 0.0)
    m1 = robot["m1"]
    m2 = robot["m2"] + carried
    l, g = robot["l"], robot["g"]
    tau = robot.get("force_lag_s", 0.0)
    y0, y1 = np.array(leg["from"]), np.array(leg["to"])
    dist = float(np.linalg.norm(y1 - y0))
    u = (y1 - y0) / dist
    lo = robot["force_min"] + robot["margin"]
    hi = robot["force_max"] - robot["margin"]
    x = ca.SX.sym("x", 5)
    crackle = ca.SX.sym("crackle")
    w = ca.SX.sym("w", 3)
    n = w / ca.norm_2(w)
    wd = x[3] * ca.DM(u)
    wdd = x[4] * ca.DM(u)
    nd = ca.jtimes(n, w, wd)
    ndd = ca.jtimes(nd, w, wd) + ca.jtimes(n, w, wdd)
    ez = ca.DM([0, 0, 1])
    acc = x[2] * ca.DM(u)
    wv = acc + g * ez
    ndd = ca.substitute(ndd, w, wv)
    nv = ca.substitute(n, w, wv)
    y = ca.DM(y0) + x[0] * ca.DM(u)
    c = y + l * nv
    cdd = acc + l * ndd
    total = m1 * (cdd + g * ez) + m2 * (acc + g * ez)
    U = ca.horzcat(*[(ca.DM(p) - c) / ca.norm_2(ca.DM(p) - c) for p in robot["pulleys"]])
    forces = ca.solve(U, total)
    xd = ca.vertcat(x[1], x[2], x[3], x[4], crackle)
    command = forces + tau * ca.jtimes(forces, x, xd)
    F = ca.Function("F", [x, crackle], [forces, command, c[2]])
    f = ca.Function("f", [x, crackle], [xd])
    opti = ca.Opti()
    N = nodes
    X = opti.variable(5, N + 1)
    Xm = opti.variable(5, N)
    S = opti.variable(1, N + 1)
    Sm = opti.variable(1, N)
    T = opti.variable()
    h = T / N
    top = robot["top"] - 0.05
    for k in range(N):
        fk, fk1, fm = f(X[:, k], S[k]), f(X[:, k + 1], S[k + 1]), f(Xm[:, k], Sm[k])
        opti.subject_to(Xm[:, k] == 0.5 * (X[:, k] + X[:, k + 1]) + h / 8 * (fk - fk1))
        opti.subject_to(X[:, k + 1] == X[:, k] + h / 6 * (fk + 4 * fm + fk1))
    for V, Sv, n_ in [(X, S, N + 1), (Xm, Sm, N)]:
        for k in range(n_):
            fo, cmd, cz = F(V[:, k], Sv[k])
            opti.subject_to(opti.bounded(lo, fo, hi))
            opti.subject_to(opti.bounded(lo, cmd, hi))
            opti.subject_to(cz <= top)
    opti.subject_to(X[:, 0] == 0)
    opti.subject_to(X[:, N] == ca.DM([dist, 0, 0, 0, 0]))
    opti.subject_to(opti.bounded(1e-3, T, 60.0))
    opti.minimize(T)
    if guess is not None:
        # A coarser solve's optimum, resampled onto these nodes.
        tg, tt, xs, ss = guess[:4]
        opti.set_initial(T, tg)
        for V, Sv, tau_ in [(X, S, np.linspace(0, 1, N + 1)), (Xm, Sm, (np.arange(N) + 0.5) / N)]:
            for i in range(5):
                opti.set_initial(V[i, :], np.interp(tau_, tt, xs[i]))
            opti.set_initial(Sv, np.interp(tau_, tt, ss))
    else:
        t_guess = leg.get("duration_s", 1.0)
        opti.set_initial(T, t_guess)
        for V, tau_ in [(X, np.linspace(0, 1, N + 1)), (Xm, (np.arange(N) + 0.5) / N)]:
            # The nonic smoothstep (rest to rest with the snap zero at both
            # ends) and its derivatives over the planner's T.
            c = [0, 0, 0, 0, 0, 126, -420, 540, -315, 70]
            for i in range(5):
                val = np.zeros_like(tau_)
                for k, ck in enumerate(c):
                    if k >= i and ck:
                        coef = ck * math.factorial(k) / math.factorial(k - i)
                        val = val + coef * tau_ ** (k - i)
                opti.set_initial(V[i, :], dist * val / t_guess**i)
    opti.solver(
        "ipopt",
        {"print_time": False},
        {"print_level": 0, "max_iter": 3000, "tol": 1e-9, "acceptable_tol": 1e-7, "sb": "yes"},
    )
    try:
        sol = opti.solve()
        val, status = sol.value, sol.stats()["return_status"]
    except RuntimeError:
        val, status = opti.debug.value, opti.stats()["return_status"]
    # The optimum on the nodes and midpoints, in time order, to warm-start a
    # finer solve.
    tt = np.concatenate([np.linspace(0, 1, N + 1), (np.arange(N) + 0.5) / N])
    order = np.argsort(tt)
    xs = np.hstack([np.atleast_2d(val(X)), np.atleast_2d(val(Xm))])[:, order]
    ss = np.concatenate([np.atleast_1d(val(S)).ravel(), np.atleast_1d(val(Sm)).ravel()])[order]
    # Where a cable's command rides its lower bound (within 0.02 N): the
    # share of the leg, and the arcs (cable, from, to in fractions of T).
    cmds = np.array([np.array(F(xs[:, k], ss[k])[1]).ravel() for k in range(xs.shape[1])])
    low = cmds.min(axis=1) < lo + 0.02
    cable = cmds.argmin(axis=1) + 1
    arcs = []
    for k in range(len(tt)):
        if low[k] and arcs and arcs[-1][0] == cable[k] and arcs[-1][2] == tt[order][k - 1]:
            arcs[-1][2] = tt[order][k]
        elif low[k]:
            arcs.append([int(cable[k]), float(tt[order][k]), float(tt[order][k])])
    bound = {"share": float(low.mean()), "arcs": [a for a in arcs if a[2] - a[1] > 0.02]}
    return float(val(T)), status, (float(val(T)), tt[order], xs, ss, bound)


def leg_key(group_name, leg):
    """A leg's identity across runs (--reuse) and in this one: the robot's
    group, the leg's name, its ends and what it carries."""
    return (group_name, leg.get("name"), tuple(leg["from"]), tuple(leg["to"]), leg.get("carried", 0.0))


def solve_optima(work):
    """A leg's three optima (T*, T*_line, T*_lag) with IPOPT's statuses and
    the seconds they took; `work` is (key, robot, leg, nodes, lag_nodes,
    no_free), a worker process's task."""
    _, robot, leg, nodes, lag_nodes, no_free = work
    t0 = time.time()
    if no_free:
        t_star, status = float("nan"), "not_solved"
    else:
        t_star, status = solve_leg(robot, leg, nodes)
    t_line, status_line = solve_line(robot, leg, nodes)
    t_lag, status_lag, _ = solve_line_lag(robot, leg, lag_nodes)
    return t_star, status, t_line, status_line, t_lag, status_lag, time.time() - t0


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("legs", help="JSON of `cabletwin experiment min_time --json`")
    ap.add_argument("--out", help="write the ratios as JSON here")
    ap.add_argument("--nodes", type=int, default=60, help="collocation intervals a leg (default 60)")
    ap.add_argument("--pick", default="", help="comma-separated leg names: only these, in each group")
    ap.add_argument("--lag-nodes", type=int, default=120,
                    help="collocation intervals of the segment's solve with the drives' lag (default 120)")
    ap.add_argument("--check", action="store_true", help="fail if T < T* or T/T*_lag > --max-ratio")
    ap.add_argument("--max-ratio", type=float, default=TARGET, help=f"with --check: the largest T/T*_lag (default {TARGET})")
    ap.add_argument("--no-free", action="store_true", help="skip the free path's solve (T*), the slowest")
    ap.add_argument("--convergence", action="store_true",
                    help="instead: T*_lag of each leg on 30, 60, 120 and 180 intervals (--out: as JSON)")
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1,
                    help="legs solved at once, one worker process each (default: the CPUs)")
    ap.add_argument("--reuse", help="an earlier --out: legs found there (same robot, name, ends, load) keep its T*")
    args = ap.parse_args()
    if args.jobs < 1:
        ap.error(f"--jobs: at least 1 worker (got {args.jobs})")
    data = json.loads(open(args.legs).read())
    picked = [n for n in args.pick.split(",") if n]

    def chosen(group):
        return [leg for leg in group["legs"] if not picked or leg["name"] in picked]

    if args.convergence:
        rows = []
        for group in data["groups"]:
            for leg in chosen(group):
                for n in (30, 60, 120, 180):
                    t0 = time.time()
                    t_lag, status, sol = solve_line_lag(group["robot"], leg, n)
                    rows.append({"robot": group["name"], "name": leg["name"], "intervals": n, "t_lag_s": t_lag,
                                 "status": status, "seconds": round(time.time() - t0, 1),
                                 "at_lower_bound": sol[4]["share"], "arcs": sol[4]["arcs"]})
                    print(f"{group['name']:>10} {leg['name']:>14}: {n:>3} intervals T*_lag = {t_lag:.5f} s ({status}, "
                          f"{rows[-1]['seconds']} s)", flush=True)
        if args.out:
            with open(args.out, "w") as fh:
                json.dump({"legs": rows}, fh, indent=1)
                fh.write("\n")
        return
    # Each leg's optima: (T*, status, T*_line, status, T*_lag, status,
    # seconds), from --reuse where the same leg was solved before (only the
    # planner's T is new), else solved on --jobs worker processes (the legs
    # are independent; the rows below keep the legs' order whatever the
    # order the solves end in).
    solved = {}
    if args.reuse:
        prev = json.loads(open(args.reuse).read())
        if prev.get("nodes") == args.nodes and prev.get("lag_nodes") == args.lag_nodes:
            for grp in prev["groups"]:
                for r in grp["legs"]:
                    if "t_lag_s" in r:
                        solved[leg_key(grp["name"], r)] = (r["t_star_s"], r["status"], r["t_line_s"], r["status_line"],
                                                           r["t_lag_s"], r["status_lag"], 0.0)
    work = [(leg_key(group["name"], leg), group["robot"], leg, args.nodes, args.lag_nodes, args.no_free)
            for group in data["groups"] for leg in chosen(group)]
    work = [w for w in work if w[0] not in solved]
    if args.jobs > 1 and len(work) > 1:
        with concurrent.futures.ProcessPoolExecutor(max_workers=args.jobs) as pool:
            solved.update(zip((w[0] for w in work), pool.map(solve_optima, work)))
    else:
        solved.update((w[0], solve_optima(w)) for w in work)
    out = {"nodes": args.nodes, "lag_nodes": args.lag_nodes, "groups": []}
    failed = 0
    for group in data["groups"]:
        rows = []
        for i, leg in enumerate(chosen(group)):
            t_star, status, t_line, status_line, t_lag, status_lag, seconds = solved[leg_key(group["name"], leg)]
            good = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
            # The free path's solve may fail (it throws the robot up, the
            # cables near slack): counted, not fatal; the segment's are.
            ok = status_line in good and status_lag in good
            failed += not ok
            ratio = leg["duration_s"] / t_star if status in good and t_star > 0 else None
            ratio_line = leg["duration_s"] / t_line if ok and t_line > 0 else None
            ratio_lag = leg["duration_s"] / t_lag if ok and t_lag > 0 else None
            if args.check and ok:
                # Never shorter than an optimum whose bounds the planner
                # keeps (less the collocation's own error); within the
                # target of the one of the same leg, the drives' lag kept.
                low = [r for r in (ratio, ratio_line, ratio_lag) if r is not None and r < 0.995]
                if low or ratio_lag > args.max_ratio:
                    print(f"{group['name']} {leg.get('name')}: T/T*_lag = {ratio_lag:.4f}, T/T*_line = {ratio_line:.4f}, "
                          f"T/T* = {ratio}: one under 0.995 or T/T*_lag over {args.max_ratio}", file=sys.stderr)
                    failed += 1
            rows.append({
                "name": leg.get("name", str(i)),
                "from": leg["from"],
                "to": leg["to"],
                "carried": leg.get("carried", 0.0),
                "duration_s": leg["duration_s"],
                "t_star_s": t_star,
                "ratio": ratio,
                "status": status,
                "t_line_s": t_line,
                "ratio_line": ratio_line,
                "status_line": status_line,
                "t_lag_s": t_lag,
                "ratio_lag": ratio_lag,
                "status_lag": status_lag,
            })
            print(
                f"{group['name']:>10} {rows[-1]['name']:>14}: T = {leg['duration_s']:.4f} s, "
                f"T* = {t_star:.4f} s (T/T* {ratio if ratio is None else round(ratio, 3)}), "
                f"on the segment {t_line:.4f} s (T/T* {ratio_line if ratio_line is None else round(ratio_line, 3)}), "
                f"with the lag {t_lag:.4f} s (T/T* {ratio_lag if ratio_lag is None else round(ratio_lag, 3)}) "
                f"({status}, {status_line}, {status_lag}, {seconds:.1f} s)",
                flush=True,
            )
        out["groups"].append({"name": group["name"], "legs": rows})
    if args.out:
        with open(args.out, "w") as fh:
            json.dump(out, fh, indent=1)
            fh.write("\n")
    if failed:
        print(f"{failed} leg(s) failed", file=sys.stderr)
        sys.exit(1)


if __name__ == "__main__":
    main()
