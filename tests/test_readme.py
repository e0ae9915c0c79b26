"""The README's numbers are printed or asserted: its quick-start snippet runs and prints what its
comments say."""
import contextlib
import io
import re
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def test_quick_start_prints_what_its_comments_say():
    text = README.read_text()
    block = re.search(r"```python\n(.*?)```", text, re.S).group(1)
    expected = []
    for line in block.splitlines():
        if line.startswith("print("):
            comment = line.split("#", 1)[1].strip()
            expected.append(comment.split(": ", 1)[0] if ": " in comment else comment)
    assert len(expected) == 2
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(block, str(README), "exec"), {"__name__": "__main__"})
    assert out.getvalue().splitlines() == expected
