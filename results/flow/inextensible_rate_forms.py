"""Issue 16 §3, the level-set area's drift at fixed h: two other forms of the tension's rate
tried against the model's, on inextensible.py's prolate vesicle (one run per call, a row of
inextensible_rate_forms.csv).  The forms are a patch, not part of the package (neither was
kept: results/flow/README.md):

    git apply results/flow/inextensible_rate_forms.patch
    PEARL_TENSION_RATE=surface   ./run.sh exec python results/flow/inextensible_rate_forms.py --h 1
    PEARL_TENSION_RATE=advected  ./run.sh exec python results/flow/inextensible_rate_forms.py --h 1
    PEARL_TENSION_RATE=projected ./run.sh exec python results/flow/inextensible_rate_forms.py --h 1
    git apply -R results/flow/inextensible_rate_forms.patch

surface: b q div_s u (the model's); advected: q b'(phi)[-u.grad phi] - b u.grad q (the same
identity cell by cell, without the facet terms of b's jumps); projected: -q beta u.grad phi -
b u.grad q, beta a P1 unknown, the lumped projection of dB/dphi (with q = 1 the discrete
level-set area's own rate under phi's lumped transport).  All three keep the saddle form's
symmetry, so the energy law (tension power = c(sigma, sigma)) holds for each.
"""
import argparse
import csv
import os
import pathlib

from dolfinx_pearl import study

HERE = pathlib.Path(__file__).resolve().parent
inextensible = study.load_script(HERE / "inextensible.py")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--h", type=float, default=1.0)
    ap.add_argument("--out", default=str(HERE / "inextensible_rate_forms.csv"))
    args = ap.parse_args()
    from dolfinx_pearl import model
    form = getattr(model, "TENSION_RATE", "surface")  # without the patch: the model's own
    if form != os.environ.get("PEARL_TENSION_RATE", "surface"):
        raise SystemExit("PEARL_TENSION_RATE is not the model's: apply the patch first")
    row = inextensible.run(h=args.h)
    row.pop("bands")
    out = pathlib.Path(args.out)
    new = not out.exists()
    with open(out, "a", newline="") as f:
        w = csv.DictWriter(f, fieldnames=["rate_form"] + inextensible.FIELDS)
        if new:
            w.writeheader()
        w.writerow(dict(rate_form=form, **{k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in row.items()}))


if __name__ == "__main__":
    main()
