#!/usr/bin/env python3
"""SysIdentPy FROLS as an independent oracle for canav's FOS (tests/it/fos_sysidentpy.rs).

Reads a CSV with columns x,y, fits a polynomial NARX model with FROLS (no order selection, a
fixed number of terms, plain least squares for the coefficients) and prints JSON:
{"terms": ["x(n-1)", "1", ...], "coefs": [...], "err": [...], "fit_seconds": best-of-R time}.
Terms use canav's notation, in FROLS's order of selection.
"""
import argparse
import json
import time

import numpy as np
from sysidentpy.basis_function import Polynomial
from sysidentpy.model_structure_selection import FROLS
from sysidentpy.parameter_estimation import LeastSquares


def term_name(code_row):
    # SysIdentPy regressor codes: 0 = constant, 1000+j = y(k-j), 2000+j = x1(k-j).
    factors = []
    for code in code_row:
        code = int(code)
        if code == 0:
            continue
        kind, lag = divmod(code, 1000)
        factors.append(("y" if kind == 1 else "x" if kind == 2 else f"x{kind - 1}", lag))
    if not factors:
        return "1"
    factors.sort(key=lambda f: (0 if f[0].startswith("x") else 1, f[0], f[1]))
    parts = []
    for f in factors:
        if parts and parts[-1][0] == f:
            parts[-1][1] += 1
        else:
            parts.append([f, 1])
    return "*".join(f"{n}(n-{l})" + (f"^{p}" if p > 1 else "") for (n, l), p in parts)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("csv")
    ap.add_argument("--xlag", type=int, required=True)
    ap.add_argument("--ylag", type=int, required=True)
    ap.add_argument("--degree", type=int, default=2)
    ap.add_argument("--n-terms", type=int, required=True)
    ap.add_argument("--repeat", type=int, default=1)
    a = ap.parse_args()

    data = np.loadtxt(a.csv, delimiter=",", skiprows=1)
    x = data[:, 0:1].copy()
    y = data[:, 1:2].copy()
    best = float("inf")
    model = None
    for _ in range(max(1, a.repeat)):
        model = FROLS(
            order_selection=False,
            n_terms=a.n_terms,
            ylag=a.ylag,
            xlag=a.xlag,
            estimator=LeastSquares(),
            basis_function=Polynomial(degree=a.degree),
            model_type="NARMAX",
        )
        t0 = time.perf_counter()
        model.fit(X=x, y=y)
        best = min(best, time.perf_counter() - t0)
    terms = [term_name(row) for row in model.final_model]
    print(
        json.dumps(
            {
                "terms": terms,
                "coefs": [float(v) for v in np.asarray(model.theta).reshape(-1)],
                "err": [float(v) for v in np.asarray(model.err).reshape(-1)[: len(terms)]],
                "fit_seconds": best,
            }
        )
    )


if __name__ == "__main__":
    main()
