"""The README shows what the project ships: its Quick start and the reference run's Table 3."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_quick_start_has_exactly_two_commands_and_ci_runs_the_second():
    text = (ROOT / "README.md").read_text()
    block = re.search(r"## Quick start\s+```bash\n(.*?)```", text, re.S)
    assert block, "no Quick start block"
    commands = [line for line in block.group(1).splitlines() if line.strip()]
    assert len(commands) == 2
    assert commands[0].endswith("impactid bench")
    assert commands[1] in (ROOT / ".ci" / "run").read_text()


def test_readme_table3_is_the_committed_reference_run():
    text = (ROOT / "README.md").read_text()
    block = re.search(r"<!-- table3:begin -->\n(.*?)<!-- table3:end -->", text, re.S)
    assert block, "README has no Table 3 block"
    reference = (ROOT / "reports" / "reference" / "table3.md").read_text()
    assert block.group(1) == reference, "README's Table 3 differs from reports/reference/table3.md"
