"""The papers' published numbers, transcribed from the text files in ``shared/seeds/``.

* ``000_…`` = Joyo et al. 2019, RAX-1 (Tables 5–8).
* ``001_…`` = Amiri & Ramli 2022, LLE (Tables 4, 5, 7, 8, 9 and the §7 text).

Only numbers printed in the papers live here, with a note wherever a cell is garbled,
missing or ambiguous (:data:`NOTES`). Nothing here is computed; ``scripts/paper_comparison.py``
puts these beside the numbers it computes on our models.
"""

from __future__ import annotations

#: Metric names of the RAX-1 Table 8 columns (smaller is better).
RAX1_COLUMNS: tuple[str, ...] = ("cost", "overshoot", "rise_time", "settling_time",
                                 "disturbance_overshoot", "ms", "normalised_average")

#: ``000_…`` Tables 6 (j1) and 7 (j2): 2-DOF PID gains ``(Kp, Ki, Kd, b, c)`` per
#: ``(controller, objective)``; N is fixed (100 for j1, 200 for j2, Table 5).
#: The text prints the label "ZN-PID" one row too high, on the PSO/ITAE row; we read the
#: rows as PSO-PID ITAE and ZN-PID "-" (the ZN gains fit Ku = 4.5, Tu = 2.1 and
#: Ku = 3.2, Tu = 1.4 exactly, docs/models.md#zn).
RAX1_GAINS: dict[str, dict[tuple[str, str], tuple[float, float, float, float, float]]] = {
    "j1": {
        ("abc", "ise"): (7.271, 9.7748, 10.0, 0.9533, 0.9826),
        ("abc", "iae"): (10.0, 9.9485, 5.8094, 0.9521, 0.9198),
        ("abc", "itse"): (7.003, 9.9345, 10.0, 0.9401, 0.9993),
        ("abc", "itae"): (7.9219, 10.0, 2.339, 0.8137, 0.6124),
        ("pso", "ise"): (6.8358, 10.0, 10.0, 1.0, 1.0),
        ("pso", "iae"): (9.9531, 8.8488, 6.0963, 1.0, 0.9535),
        ("pso", "itse"): (10.0, 10.0, 9.9951, 1.0, 1.0),
        ("pso", "itae"): (10.0, 10.0, 3.3444, 1.0, 1.0),
        ("zn", "-"): (2.7, 2.5714, 0.7087, 1.0, 1.0),
    },
    "j2": {
        ("abc", "ise"): (8.7359, 10.0, 0.7251, 1.0, 0.9717),
        ("abc", "iae"): (7.229, 10.0, 0.5594, 0.9999, 0.7415),
        ("abc", "itse"): (10.0, 10.0, 0.6289, 1.0, 0.6926),
        ("abc", "itae"): (4.8276, 10.0, 0.5214, 1.0, 0.8247),
        ("pso", "ise"): (11.011, 20.0, 1.1377, 1.0, 1.0),
        ("pso", "iae"): (6.1177, 20.0, 0.5864, 1.0, 0.9625),
        ("pso", "itse"): (4.0505, 20.0, 0.4883, 0.1, 0.8429),
        ("pso", "itae"): (4.7981, 20.0, 0.3883, 0.1, 0.1),
        ("zn", "-"): (1.92, 2.7429, 0.3360, 1.0, 1.0),
    },
}

#: ``000_…`` Table 8 per joint and ``(controller, objective)``: best cost, overshoot (%),
#: rise time (s), settling time (s), disturbance overshoot (%), Ms, normalised average.
#: ``None`` = printed as "-" (ZN has no cost and no normalised average).
RAX1_TABLE8: dict[str, dict[tuple[str, str], tuple[float | None, ...]]] = {
    "j1": {
        ("pso", "iae"): (0.219, 3.1780, 0.0641, 0.3, 6.6, 1.24, 0.2326),
        ("abc", "iae"): (0.16375, 0.0, 0.0750, 0.15, 6.5, 1.23, 0.1643),
        ("pso", "ise"): (0.0292, 6.8484, 0.0349, 0.9244, 6.5, 1.37, 0.4346),
        ("abc", "ise"): (0.0283, 4.9856, 0.0360, 0.1058, 6.4, 1.37, 0.2476),
        ("pso", "itse"): (0.1065, 7.7363, 0.0345, 0.254, 5.5, 1.38, 0.3771),
        ("abc", "itse"): (0.1457, 6.5768, 0.0350, 0.1217, 6.4, 1.37, 0.2762),
        ("pso", "itae"): (1.8319, 17.2245, 0.0958, 0.9244, 7.7, 1.15, 0.6496),
        ("abc", "itae"): (1.7792, 1.8361, 0.2748, 0.4130, 10.2, 1.11, 0.5541),
        ("zn", "-"): (None, 51.4168, 0.2819, 4.5369, 51.1, 1.91, None),
    },
    "j2": {
        ("pso", "iae"): (0.0809, 22.0742, 0.0159, 0.1452, 11.5, 1.62, 0.2425),
        ("abc", "iae"): (0.1304, 4.4458, 0.0211, 0.1123, 11.5, 1.62, 0.1541),
        ("pso", "ise"): (0.0192, 46.2938, 0.0093, 0.1243, 6.9, 2.0, 0.3583),
        ("abc", "ise"): (0.0224, 29.9438, 0.0131, 0.1115, 9.6, 1.80, 0.1983),
        ("pso", "itse"): (0.2021, 3.0304, 0.5020, 0.9666, 15.4, 1.50, 0.3637),
        ("abc", "itse"): (0.0936, 5.9488, 0.0192, 0.1082, 8.7, 1.80, 0.2863),
        ("pso", "itae"): (1.0296, 0.0, 0.4208, 0.6515, 15.1, 1.43, 0.5296),
        ("abc", "itae"): (1.5827, 5.1007, 0.0216, 0.0954, 15.6, 1.53, 0.3708),
        ("zn", "-"): (None, 10.2841, 0.0284, 1.4003, 37.1, 1.3168, None),
    },
}

#: Ku, Tu (s) that the paper's ZN gains fit with Kp = 0.6 Ku, Ki = 1.2 Ku/Tu,
#: Kd = 0.075 Ku Tu (docs/models.md#zn; the paper does not print them).
RAX1_ZN_KU_TU: dict[str, tuple[float, float]] = {"j1": (4.5, 2.1), "j2": (3.2, 1.4)}

#: ``001_…`` Table 5, step responses: settling time (s), overshoot (%), AE (rad).
LLE_TABLE5: dict[str, dict[str, tuple[float, float, float]]] = {
    "hip": {"ga": (1.6, 49.04, 0.026), "pso": (1.16, 16.25, 0.022), "abbo": (1.0, 4.3, 0.015)},
    "knee": {"ga": (1.5, 14.86, 0.028), "pso": (1.2, 25.06, 0.018),
             "abbo": (0.2, 1.97, 0.012)},
}

#: ``001_…`` Table 7: mean AE (rad) over 10 runs, and the one-way ANOVA p-value.
LLE_TABLE7: dict[str, dict[str, float]] = {
    "hip": {"bbo_c": 0.0466, "bbo_c_alpha": 0.0438, "abbo": 0.0355, "p": 0.03297},
    "knee": {"bbo_c": 0.0480, "bbo_c_alpha": 0.0382, "abbo": 0.0317, "p": 0.0384},
}

#: ``001_…`` §7 text: iterations to reach 80 % of the optimal value. The text names the
#: third algorithm "BBO", while Fig. 13 and Table 7 compare ABBO, BBO-C and BBO-C-α; the
#: numbers are stored under the names the text uses.
LLE_CONV80: dict[str, dict[str, int]] = {
    "hip": {"abbo": 13, "bbo_c": 39, "bbo": 63},
    "knee": {"abbo": 33, "bbo_c": 57, "bbo": 130},
}

#: ``001_…`` Table 8: ABBO gains of the filtered PID of eq. 12, ``(Kp, Ki, Kd, N)``.
LLE_TABLE8: dict[str, tuple[float, float, float, float]] = {
    "hip": (0.633, 3.8251, 6.9418, 38.6768),
    "knee": (0.3141, 1.3625, 2.7641, 68.1906),
}

#: ``001_…`` Table 9 (experiment on the prototype, gait of eqs. 41–44 with Table 8 gains):
#: ME, AE, "RSME", IAE (rad) per side and joint.
LLE_TABLE9: dict[str, dict[str, tuple[float, float, float, float]]] = {
    "left": {"hip": (0.058, 0.020, 0.133, 0.263), "knee": (0.131, 0.024, 0.147, 0.286)},
    "right": {"hip": (0.055, 0.021, 0.138, 0.250), "knee": (0.141, 0.021, 0.135, 0.268)},
}

#: ``001_…`` Table 4 (GA, PSO, ABBO) settings beyond 40 × 400 and RMSE.
LLE_TABLE4: dict[str, dict[str, float]] = {
    "ga": {"mutation_prob": 0.1, "crossover_prob": 0.1},
    "pso": {"inertia": 1.2, "c1": 2.0, "c2": 2.0},
    "abbo": {"mutation_prob": 0.1},
}

#: Garbled, missing or ambiguous cells, quoted on the comparison page.
NOTES: tuple[str, ...] = (
    "000_ Tables 6–7: the label 'ZN-PID' is printed one row too high (on the PSO-PID ITAE "
    "row); we read the last two rows as PSO-PID/ITAE and ZN-PID.",
    "000_ Tables 6–8: the step size, simulation length and saturation limits are not given; "
    "we use a 1 rad step, |u| ≤ 10 (docs/models.md#rax1-linear).",
    "000_ Table 8: the size and timing of the disturbance behind 'Disturbance O.S' are not "
    "given; ours is a step load of 10 % of the input limit once the step has settled.",
    "000_ Table 8: PSO-PID ISE and ITAE on j1 share the settling time 0.9244 s, possibly a "
    "copy error.",
    "000_ Table 8: the set over which eq. 23 normalises (per objective block or the whole "
    "table, which columns) is not stated.",
    "000_ Table 8: ZN-PID has no cost and no normalised average ('-').",
    "000_ Table 7: every ABC-PID row of joint 2 has Ki = 10 and Kp, Kd ≤ 10, while Table 5 "
    "bounds joint 2 at 20 and the PSO-PID rows reach Ki = 20: as if ABC ran on joint 2 with "
    "joint 1's bounds (our reading; the paper does not say).",
    "000_: the ZN gains come with no Ku/Tu and no plant to find them on; eq. 9 gives no Ku "
    "(both joints are undamped under P control).",
    "001_ Table 2: L = 1.3720 H (read as 1.372 mH, docs/models.md#lle-inductance).",
    "001_ Table 5: the step size, its sign and the simulation length are not given; ours is "
    "a 0.5 rad step over 3 s, into flexion for the knee (−0.5 rad, inside its ROM), the "
    "leg's other joint held at 0 by its Table 8 gains.",
    "001_ §7 text: 'Overshoot for ABBO ... is 91% and 73% less than PSO and GA': from Table 5 "
    "(hip) it is 91 % less than GA (49.04 %) and 74 % less than PSO (16.25 %); the names are "
    "swapped.",
    "001_ Table 5: only one run per algorithm is reported (no seed, no spread).",
    "001_ Table 7: the objective and reference of the 10 runs are not stated; the text calls "
    "them 'average error of trajectory error' and the tuning objective is RMSE (Table 4).",
    "001_ §7: the 80 % convergence text names ABBO, BBO-C and 'BBO', while Fig. 13 compares "
    "ABBO, BBO-C and BBO-C-α; '80 percent of its optimal value' is not defined further.",
    "001_ Table 9: 'RSME' (0.133–0.147 rad) exceeds ME (0.055–0.141 rad), which is "
    "impossible for a root mean square of the same error; the column is garbled.",
    "001_ eqs. 41–44: f is not given numerically (we use f = π rad/s, a 2 s stride).",
    "001_ Table 4: PSO inertia 1.2 (constant, > 1) with c1 = c2 = 2; no velocity limit given.",
    "001_ Table 4: GA crossover probability 0.1 and mutation 0.1, no operators named.",
)
