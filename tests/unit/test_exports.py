"""Export column names: units in every name, valid identifiers, one per scalar."""

from coopcarry import channels as ch


def test_every_signal_has_export_columns_that_are_unique_identifiers_with_units():
    cols = [c for e in ch.SIGNALS for c in ch.export_columns(e)]
    names = [n for n, _ in cols]
    assert len(names) == len(set(names)) == sum(w for _, w in ch.SIGNALS.values())
    assert all(n.isidentifier() and len(n) <= 63 for n in names)  # MATLAB field names
    assert set(ch.UNITS) == set(ch.SIGNALS)


def test_the_robot_leads_columns_and_the_sensor_axes_carry_their_own_units():
    assert ch.export_columns("signals/human/truth/schedule_time") == [
        ("human_truth_schedule_time_s", "s")
    ]
    assert ch.export_columns("signals/human/truth/stiffness") == [
        ("human_truth_stiffness_npm", "N/m")
    ]
    assert [u for _, u in ch.export_columns("signals/force/sensor")] == ["N"] * 3 + ["N m"] * 3
    assert ch.export_columns("signals/controller/state") == [("controller_state", "")]
