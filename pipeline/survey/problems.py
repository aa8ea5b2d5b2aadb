"""Problems found in a survey folder, and the two ways readers report them.

Every reader takes a `Problems` sink. `validate_survey` passes a collecting
sink so that one pass finds every problem; the `Survey` accessors pass a
raising sink so that a reader stops at the first problem with a
`SurveyInvalid` that names the file and line (CONVENTIONS.md §11).
"""

from __future__ import annotations

import re
from collections import Counter
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from pipeline.errors import SurveyError

# Line breaks inside a message (third-party errors such as rosbags' YAML errors span lines);
# str(Problem) folds them so that every problem prints as one line.
_BREAKS = re.compile(r"\s*[\r\n\x0b\x0c\x1c-\x1e\x85\u2028\u2029]+\s*")


def one_line(text: str) -> str:
    return _BREAKS.sub(" ", text)


@dataclass(frozen=True)
class Problem:
    """One broken rule of SURVEY_FORMAT.md, as one line."""

    file: Path
    where: str | None  # "line 12", "frame 341", "key camera.time_offset_s", "topic /x message 3"
    message: str

    def __str__(self) -> str:
        if self.where is None:
            return f"{self.file}: {one_line(self.message)}"
        return f"{self.file}:{one_line(self.where)}: {one_line(self.message)}"


class SurveyInvalid(SurveyError):
    """A survey folder breaks SURVEY_FORMAT.md; `.problems` holds every problem found."""

    def __init__(self, problems: list[Problem], survey: Path | None = None) -> None:
        self.problems = list(problems)
        self.survey = survey
        head = f"survey {survey} is invalid" if survey is not None else "invalid survey"
        lines = [f"{head}: {len(self.problems)} problem(s)"] + [str(p) for p in self.problems]
        super().__init__("\n".join(lines))


class Problems:
    """A sink that collects problems, capping how many one file may report."""

    def __init__(self, max_per_file: int = 20) -> None:
        self.items: list[Problem] = []
        self._per_file: Counter[Path] = Counter()
        self._suppressed: Counter[Path] = Counter()
        self.max_per_file = max_per_file

    def add(self, file: Path, where: str | None, message: str) -> None:
        self._per_file[file] += 1
        if self._per_file[file] > self.max_per_file:
            self._suppressed[file] += 1
            return
        self.items.append(Problem(file, where, message))

    def __len__(self) -> int:
        return sum(self._per_file.values())

    def count(self) -> int:
        """Problems reported so far, suppressed ones included."""
        return len(self)

    def result(self) -> list[Problem]:
        """The problems, with one closing line per file whose problems were capped."""
        tail = [
            Problem(f, None, f"... and {n} more problem(s) in this file")
            for f, n in self._suppressed.items()
        ]
        return self.items + tail

    @contextmanager
    def guard(self, file: Path, what: str) -> Iterator[None]:
        """Turn an unexpected exception of a reader into a problem (validation never raises)."""
        try:
            yield
        except SurveyInvalid:
            raise
        except Exception as exc:  # noqa: BLE001 - validation must report, not raise
            self.add(file, None, f"could not read {what}: {type(exc).__name__}: {exc}")


class RaisingProblems(Problems):
    """A sink that raises `SurveyInvalid` at the first problem."""

    def add(self, file: Path, where: str | None, message: str) -> None:
        raise SurveyInvalid([Problem(file, where, message)])

    @contextmanager
    def guard(self, file: Path, what: str) -> Iterator[None]:
        try:
            yield
        except SurveyInvalid:
            raise
        except Exception as exc:
            problem = Problem(file, None, f"could not read {what}: {type(exc).__name__}: {exc}")
            raise SurveyInvalid([problem]) from exc
