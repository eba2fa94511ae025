"""Table 3 as the paper has it (issue 23): its columns, marks, Method and Needed-measurement text word for word
(held against tests/data/paper/table3.txt, copied from the paper), then what implements each system here."""

from pathlib import Path

from impactid.comparison.metrics import estimator_metrics
from impactid.report import table3

FIXTURE = Path(__file__).parent / "data" / "paper" / "table3.txt"


def _paper_table():
    rows = [line.rstrip("\n").split("\t") for line in FIXTURE.read_text(encoding="utf-8").splitlines() if "\t" in line]
    header, body = rows[0], rows[1:]
    assert header[0] == ""
    return header[1:], {r[0]: r[1:] for r in body}


def test_the_paper_rows_are_the_papers_table_word_for_word():
    columns, rows = _paper_table()
    assert tuple(columns) == table3.PAPER_COLUMNS
    assert set(rows) == set(table3.PAPER_TABLE)
    for name, cells in rows.items():
        assert tuple(cells) == table3.PAPER_TABLE[name], name


def test_the_papers_latex_reads_as_plain_text():
    assert table3.latex_text(r"$\tau_m, Q, \dot{Q}, \ddot{Q}$") == "τ_m, Q, Q̇, Q̈"
    assert table3.latex_text(r"$\tau_m, Q, \dot{Q}, F_{base}, T_{base}$") == "τ_m, Q, Q̇, F_base, T_base"


def _metrics(detected, n=10, planar=True, two=False):
    records = []
    for k in range(n):
        rec = {"label": "x", "detected": k < detected, "valid_detection": k < detected, "impact_link": 3,
               "impact_magnitude": 100.0, "status": "identified" if k < detected else "none"}
        if k < detected:
            rec.update(detection_delay_ms=5.0, isolated_correctly=True, force_error_n=0.5 + 0.01 * k,
                       angle_error_deg=0.1, d_c_error_m=0.01, tau_ext_error_nm=[0.1, 0.1, 0.1])
        if two:
            rec.update(two_contact=True, count="2" if k < detected else "0", both_reported=k < detected,
                       both_isolated=k < detected, confident_wrong=False, confident_single=False,
                       contacts_truth=[{"role": "distal", "link": 3, "magnitude": 100.0, "beyond_sensor": True},
                                       {"role": "proximal", "link": 1, "magnitude": 80.0, "beyond_sensor": False}],
                       force_error_pct_distal=1.0)
        records.append(rec)
    free = [{"label": "x", "detected": False, "false_alarms": 0, "duration_s": 30.0}]
    return estimator_metrics(records, free, "joint_torque", 30.0 / 3600, 3, planar, seed=0, name="t")


def _results():
    def info(est_id, model="nominal", label=None, needs=("q", "qd", "tau_m"), output="joint_torque"):
        return {"id": est_id, "params": {}, "output": output, "method": f"{est_id} method", "needs": list(needs),
                "uses": [], "model": model, "variant_of": label or est_id}

    estimators = {
        "direct": info("direct"), "momentum": info("momentum"),
        "base-wrench": info("base-wrench", needs=("q", "qd", "tau_m", "base_wrench"), output="joint_torque_and_force"),
        "iskandar": info("iskandar", needs=("q", "qd", "tau_j", "ft_wrench"), output="multi_contact"),
        "zurlo": info("zurlo", output="joint_torque_and_energy"),
        "zurlo · friction identified": info("zurlo", model="friction", label="zurlo", output="joint_torque_and_energy"),
        "kalman": info("kalman"),
    }

    def scenario(sensors, labels, qdd=False, two=False):
        return {"planar": True, "robot": "planar3", "sensors": sensors, "plant_sensors": {"measure_qdd": qdd},
                "estimators": {label: _metrics(8 if label != "zurlo" else 5, two=two) for label in labels}}

    scenarios = {
        "realistic": scenario("realistic", ["direct", "momentum", "base-wrench", "zurlo", "zurlo · friction identified",
                                            "kalman"]),
        "realistic-accel": scenario("realistic-accel", ["direct"], qdd=True),
        "redundant": scenario("redundant", ["iskandar", "momentum"]),
        "two-contact": scenario("redundant", ["iskandar", "momentum", "direct", "base-wrench",
                                              "zurlo · friction identified"], two=True),
    }
    return {"order": {"sets": list(scenarios), "estimators": list(estimators)}, "scenarios": scenarios,
            "estimators": estimators, "timing": {}}


def _cells(text, row):
    line = next(line for line in text.splitlines() if line.startswith(f"| {row} |"))
    return [c.strip() for c in line.strip().strip("|").split(" | ")][1:]


def test_generated_table3_carries_the_papers_cells_and_every_system_measured():
    text = table3.render(_results())
    header = text.splitlines()[0]
    assert header == "| | " + " | ".join(table3.PAPER_COLUMNS) + " |"
    for row in ("Detection", "Isolation", "Identification", "Method", "Needed measurements"):
        assert _cells(text, f"{row} (paper)") == [table3.paper_cell(row, c).replace("|", "\\|") for c in table3.PAPER_COLUMNS]
    assert "not implemented" not in text and "not run" not in text.split("The (paper) rows")[0]
    measured_on = _cells(text, "Measured on")
    assert measured_on[0] == "q̈ measured: `realistic-accel`<br>q̈ from q̇: `realistic`"
    assert measured_on[3] == "`redundant`"  # Iskandar where its sensors are
    assert _cells(text, "Implemented as")[4].startswith("`zurlo · friction identified`")  # the identified friction
    detection = _cells(text, "Detection, measured")
    assert detection[0].startswith("q̈ measured: 8/10") and "<br>q̈ from q̇: 8/10" in detection[0]
    assert _cells(text, "Two contacts, measured")[3].startswith("`two-contact`: both reported 8/10, both isolated 8/10")
    # the other estimators: one row each in a second table, not extra columns
    other = text.split("The other estimators")[1]
    assert "| kalman |" in other and "| momentum |" not in other and "| zurlo |" in other
    assert len(header.split(" | ")) == 1 + len(table3.PAPER_COLUMNS)


def test_table3_html_fits_the_page():
    from impactid.report.render import _fit_table3

    body = "<h2>Table 3, generated</h2><table><tr></tr></table><p/><table></table><h2>Set</h2><table></table>"
    out = _fit_table3(body)
    assert out.count('<table class="t3">') == 2 and out.endswith("<h2>Set</h2><table></table>")
