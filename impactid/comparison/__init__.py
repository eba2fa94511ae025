"""The comparison: scenario sets, runner, metrics, Table 3, figures, report and speed benchmark."""
