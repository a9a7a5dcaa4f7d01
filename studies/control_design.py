#!/usr/bin/env python3
"""The closed-loop study's design report: the margins of the shipped tuning
(:func:`deasense.analysis.control_design.report`), or with ``--decompose [--former]`` the
tracking error split by source (:func:`deasense.analysis.control_design.decompose`).

    python studies/control_design.py
    python studies/control_design.py --decompose [--former]
"""
import sys

from deasense.analysis.control_design import FORMER_GAINS, decompose, report, shipped_gains

if __name__ == "__main__":
    if "--decompose" in sys.argv:
        gains = FORMER_GAINS if "--former" in sys.argv else shipped_gains()
        result = decompose({f"controller.{k}": v for k, v in gains.items()}
                           | ({"controller.gamma": 0.0} if "--former" in sys.argv else {}))
        for key, value in result.items():
            print(f"{key:24s} {value * 1e6:6.1f} um")
    else:
        print(report())
