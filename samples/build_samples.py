"""Rebuild the sample workbooks in this folder from the schema's template generator.

    python samples/build_samples.py

RV-40E-121.xlsx: the paper's case (Table 2 geometry, Table 1 bands, the optimised
modification -0.040 / -0.070 of section 4.1) with realistic stage-1 bands for ground
grade 5-6 gears (MODEL_NOTES, Stage 1; ISO 1328-1 grade 6 for m = 1.5, d = 18 mm gives
single pitch about 6.5 um and helix about 8.5 um).
motor-assembly-gap.xlsx: the motor assembly gap of Drake (ed.), *Dimensioning and
Tolerancing Handbook*, McGraw-Hill 1999, ch. 9, converted from inches to mm (published:
worst case 0.0615 +- 0.0955 in, RSS +- 0.0381 in, MRSS +- 0.0505 in).

pin-in-bore.xlsx: the formula model's worked example (tolalloc.formula_example: an H7/g6 pin
in a bore located by +-0.005 mm coordinates, ISO 286-2 limits), with a least-cost worst-case
allocation: the linearised stack sees no effect of the locations (slope 0 at the nominal),
the formula's true worst case does, and the allocation is verified on it.

gearbox-end-play-and-seal-gap.xlsx: two outputs of one set of rows (an Outputs sheet and a
Sensitivity[NAME] column per output, README "Several outputs"): a shaft's end play (housing
less two bearings and a spacer) and the seal gap (housing less the cover spigot and the seal),
the housing length shared; the worst case of the end play leaves its window, and one
statistical least-cost allocation serves both windows.

pin-in-bore-two-gaps.xlsx: two outputs of a formula model (an Outputs sheet with a Formula
per output): the pin in a bore above, its smallest radial clearance (near side,
(D - d) / 2 - e, the Model sheet's B7) and its largest gap (far side, (D - d) / 2 + e, a
formula typed in the Outputs sheet), the same rows: the near gap fails by interference, the
far one by too much play, and the joint Monte Carlo evaluates both formulas on the same draw.

RV-40E-121-stages.xlsx: the RV sample's rows with an Outputs sheet of three outputs, each a
Stage (README "Several outputs"): stage 1 (the involute gears) alone, stage 2 (the
cycloid-pin mesh, its modification backlash 0.1095 arcmin its constant) alone and the total
lost motion, each its own window; no allocation (the joint allocation is linear), the
profile optimiser and the stagger design left to a single-output run.
"""
from __future__ import annotations

import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from tolalloc import rv  # noqa: E402
from tolalloc import formula_example  # noqa: E402
from tolalloc.schema import (CONTRIBUTORS_SHEET, OUTPUT_FORMULA_HEADER,  # noqa: E402
                             OUTPUT_SENSITIVITY_HEADER, OUTPUT_STAGE_HEADER, OUTPUTS_HEADERS,
                             OUTPUTS_SHEET)
from tolalloc.template import build_formula_example, build_workbook  # noqa: E402
from tolalloc.xlsxio import save_workbook  # noqa: E402

RV_SETTINGS = {
    "model": "rv-reducer", "upper_limit": 1.0, "lower_limit": 0.0,
    "ratio": 121, "pin_circle_radius": 64, "pin_radius": 3, "eccentricity": 1.3,
    "cycloid_teeth": 39, "shortening_coefficient": 0.8125, "sun_teeth": 12, "planet_teeth": 36,
    "module": 1.5, "pressure_angle": 20, "equidistant_modification": -0.040,
    "shift_modification": -0.070, "kn": 0, "stagger_angle": 0, "samples": 100_000, "seed": 121,
    # allocate statistically at the 99.73 % yield; the profile optimiser with the target that
    # reproduces the paper's -0.040 / -0.070 (tolalloc.profile.paper_comparison)
    "method": "least-cost", "criterion": "statistical", "yield_target": "99.73%",
    "optimise_profile": "yes", "profile_target": 0.0228, "min_modification_backlash": 0.1095,
    # design a stagger angle that frees 90 % of units of stage-2 clearance, preload <= 0.5'
    "stagger_fraction": 0.9, "max_preload": 0.5,
}

#: stage-1 bands (mm) for ground grade 5-6 gears; stages 2-3 use the paper's Table 1
STAGE1_BANDS = {
    "sun_tooth_thickness": (-0.015, -0.005, "Ground, docs/model.md Stage 1 realistic range"),
    "planet_tooth_thickness": (-0.015, -0.005, "Ground, docs/model.md Stage 1 realistic range"),
    "stage1_center_distance_error": (-0.010, 0.010, "Housing bore positions"),
    "sun_base_pitch_error": (-0.005, 0.005, "ISO 1328-1 grade 6"),
    "planet_base_pitch_error": (-0.005, 0.005, "ISO 1328-1 grade 6"),
    "helix_deviation": (0.0, 0.008, "ISO 1328-1 grade 6; fx = Fbeta, fy = Fbeta/2 by default"),
}


def rv_rows() -> list[dict]:
    rows = []
    for known in rv.RV_CONTRIBUTORS:
        if known.id in ("parallelism_x", "parallelism_y"):
            continue
        if known.stage == 1:
            lower, upper, note = STAGE1_BANDS[known.id]
        else:
            lower, upper = known.typical
            note = f"Paper Table 1 ({known.symbol}); docs/model.md Stage 2"
        rows.append({"ID": known.id, "Description": known.description, "Stage": known.stage,
                     "Lower": round(lower * 1000, 6), "Upper": round(upper * 1000, 6),
                     "Unit": "um", "Distribution": "uniform", "Notes": note,
                     # what grinding / fine boring holds, and a reciprocal cost per row
                     "Min width": 1.0 if known.stage > 1 else 2.0, "Cost B": 1.0, "Cost k": 1})
    return rows


#: Drake ch. 9 motor assembly: (description, lower, upper, sensitivity, nominal) in inches;
#: every band is +-3 sigma (normal), the chapter's RSS assumption
DRAKE_MOTOR = [
    ("Screw thread length", -0.031, 0.0, -1, 0.375),
    ("Washer length", -0.002, 0.002, 1, 0.032),
    ("Inner bearing cap turned length", -0.003, 0.003, 1, 0.060),
    ("Bearing length", -0.015, 0.0, 1, 0.438),
    ("Spacer turned length", -0.005, 0.005, 1, 0.120),
    ("Rotor length", -0.004, 0.010, 1, 1.500),
    ("Spacer turned length", -0.005, 0.005, 1, 0.120),
    ("Bearing length", -0.015, 0.0, 1, 0.438),
    ("Pulley casting length", -0.007, 0.007, 1, 0.450),
    ("Shaft turned length", 0.0, 0.012, -1, 3.019),
    ("Tapped hole depth", -0.030, 0.030, 1, 0.300),
]
MM_PER_INCH = 25.4


def motor_rows() -> list[dict]:
    return [{"ID": chr(ord("A") + j), "Description": name, "Nominal": round(nominal * MM_PER_INCH, 6),
             "Lower": round(lower * MM_PER_INCH, 6), "Upper": round(upper * MM_PER_INCH, 6),
             "Sensitivity": a, "Distribution": "normal",
             "Notes": "Drake 1999 ch. 9 motor assembly (inches x 25.4)"}
            for j, (name, lower, upper, a, nominal) in enumerate(DRAKE_MOTOR)]


MOTOR_SETTINGS = {"model": "linear", "output_unit": "mm", "lower_limit": 0.0,
                  "upper_limit": round(0.125 * MM_PER_INCH, 6), "samples": 100_000, "seed": 1999}


PIN_SETTINGS = {"method": "least-cost", "criterion": "worst-case"}


def pin_rows() -> list[dict]:
    """The worked example's rows, each free to move 10 um beyond its band (the envelopes) at
    a reciprocal cost: the allocation may shift the fit but not loosen it without paying."""
    return [{"ID": r.id, "Description": r.description, "Nominal": r.nominal,
             "Lower": r.lower, "Upper": r.upper, "Unit": "mm", "Distribution": r.distribution,
             "Envelope lower": round(r.lower - 0.010, 6), "Envelope upper": round(r.upper + 0.010, 6),
             "Min width": 0.005, "Cost B": 1.0, "Cost k": 1,
             "Notes": "tolalloc.formula_example (ISO 286-2 H7/g6; +-0.005 coordinates)"}
            for r in formula_example.ROWS]


GEARBOX_SETTINGS = {"model": "linear", "output_unit": "mm", "samples": 100_000, "seed": 2024,
                    "method": "least-cost", "criterion": "statistical",
                    "yield_target": "99.73%", "joint_yield_target": "99.73%"}
#: (name, lower limit, upper limit) [mm] of the gearbox's outputs
GEARBOX_OUTPUTS = (("end play", 0.05, 0.40), ("seal gap", 0.30, 0.70))
#: (ID, description, nominal, lower, upper, sensitivity to end play, to the seal gap) [mm];
#: a blank sensitivity: the row does not enter that output
GEARBOX_ROWS = (
    ("HSG", "Housing length, bearing seat to bearing seat", 60.00, -0.05, 0.05, 1, 1),
    ("BRG1", "Bearing 1 width", 16.00, -0.12, 0.0, -1, None),
    ("BRG2", "Bearing 2 width", 16.00, -0.12, 0.0, -1, None),
    ("SPC", "Spacer length", 27.80, -0.03, 0.03, -1, None),
    ("COV", "Cover spigot length", 56.50, -0.04, 0.04, None, -1),
    ("SEAL", "Seal width", 3.00, -0.05, 0.05, None, -1),
)


def gearbox_workbook():
    """The linear template with the gearbox's rows, a Sensitivity[NAME] column per output
    right of the template's columns and the Outputs sheet (schema.OUTPUTS_HEADERS)."""
    wb = build_workbook("linear", GEARBOX_SETTINGS, [
        {"ID": i, "Description": text, "Nominal": nominal, "Lower": lower, "Upper": upper,
         "Unit": "mm", "Distribution": "normal", "Notes": "gearbox sample (illustrative)"}
        for i, text, nominal, lower, upper, _, _ in GEARBOX_ROWS])
    ws = wb[CONTRIBUTORS_SHEET]
    first = ws.max_column + 1
    for k, (name, _, _) in enumerate(GEARBOX_OUTPUTS):
        ws.cell(row=1, column=first + k, value=OUTPUT_SENSITIVITY_HEADER.format(name=name))
        for r, row in enumerate(GEARBOX_ROWS, start=2):
            if row[5 + k] is not None:
                ws.cell(row=r, column=first + k, value=row[5 + k])
    outputs = wb.create_sheet(OUTPUTS_SHEET)
    outputs.append(list(OUTPUTS_HEADERS))
    for name, lower, upper in GEARBOX_OUTPUTS:
        outputs.append([name, lower, upper, None, "mm"])
    return wb


#: the pin's two gaps [mm]: (name, lower limit, upper limit, Formula cell): the Model sheet's
#: near-side clearance, and the far side typed over its offset e (Model!B5)
GAPS = (("near gap", 0.0, 0.02, "Model!B7"), ("far gap", 0.0, 0.022, "=(bore-pin)/2+Model!B5"))


def pin_gaps_workbook():
    """The formula example with an Outputs sheet of its two gaps in place of output_cell and
    the Settings' window; (workbook, cached values)."""
    workbook, cached = build_formula_example(
        {"output_cell": None, "lower_limit": None, "upper_limit": None, "method": "none"})
    outputs = workbook.create_sheet(OUTPUTS_SHEET)
    outputs.append(list(OUTPUTS_HEADERS) + [OUTPUT_FORMULA_HEADER])
    for name, lower, upper, formula in GAPS:
        outputs.append([name, lower, upper, None, "mm", formula])
    return workbook, cached


#: the RV sample's settings for its stage outputs: no allocation, optimiser or stagger design
RV_STAGES_SETTINGS = {**{k: v for k, v in RV_SETTINGS.items()
                         if k not in ("method", "criterion", "optimise_profile", "profile_target",
                                      "min_modification_backlash", "stagger_fraction",
                                      "max_preload")},
                      "lower_limit": None, "upper_limit": None, "method": "none"}
#: (name, lower, upper, Stage) [arcmin]: stage 1's worst case is about [-0.037, 0.118] (its
#: root term can take it below 0), stage 2's [-1.25, 1.28] around its 0.1095 modification
#: backlash, the total the RV sample's own window
RV_STAGE_OUTPUTS = (("stage 1", 0.0, 0.12, 1), ("stage 2", -0.6, 0.7, 2),
                    ("lost motion", 0.0, 1.0, "total"))


def rv_stages_workbook():
    """The RV sample's rows with an Outputs sheet of a stage a row (schema.OUTPUT_STAGE_HEADER)."""
    wb = build_workbook("rv-reducer", RV_STAGES_SETTINGS, rv_rows())
    outputs = wb.create_sheet(OUTPUTS_SHEET)
    outputs.append(list(OUTPUTS_HEADERS) + [OUTPUT_STAGE_HEADER])
    for name, lower, upper, stage in RV_STAGE_OUTPUTS:
        outputs.append([name, lower, upper, None, "arcmin", stage])
    return wb


def main() -> None:
    # not marked as tolalloc output: users fill these in, and a run must never replace them
    save_workbook(build_workbook("rv-reducer", RV_SETTINGS, rv_rows()), HERE / "RV-40E-121.xlsx",
                  mark_as_output=False)
    save_workbook(build_workbook("linear", MOTOR_SETTINGS, motor_rows()),
                  HERE / "motor-assembly-gap.xlsx", mark_as_output=False)
    workbook, cached = build_formula_example(PIN_SETTINGS, pin_rows())
    save_workbook(workbook, HERE / "pin-in-bore.xlsx", cached_values=cached, mark_as_output=False)
    save_workbook(gearbox_workbook(), HERE / "gearbox-end-play-and-seal-gap.xlsx",
                  mark_as_output=False)
    workbook, cached = pin_gaps_workbook()
    save_workbook(workbook, HERE / "pin-in-bore-two-gaps.xlsx", cached_values=cached,
                  mark_as_output=False)
    save_workbook(rv_stages_workbook(), HERE / "RV-40E-121-stages.xlsx", mark_as_output=False)
    print("wrote", HERE / "RV-40E-121.xlsx", HERE / "motor-assembly-gap.xlsx",
          HERE / "pin-in-bore.xlsx", HERE / "gearbox-end-play-and-seal-gap.xlsx",
          HERE / "pin-in-bore-two-gaps.xlsx", "and", HERE / "RV-40E-121-stages.xlsx")


if __name__ == "__main__":
    main()
