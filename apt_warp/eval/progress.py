"""Progress over an evaluation's runs: a tqdm bar on a terminal, or, with the bar off (``--no-progress``,
a log file), one line per finished run with its numbers and wall time, so a long eval never goes silent."""

from __future__ import annotations

import time


class RunProgress:
    """``for case in RunProgress(cases, "eval", bar=True): p.start(label); ...; p.done(success=0.5)``."""

    def __init__(self, items, tag: str, bar: bool) -> None:
        self.items, self.tag = list(items), tag
        self._bar = None
        if bar:
            from tqdm import tqdm

            self._bar = tqdm(total=len(self.items), desc=tag, unit="run", dynamic_ncols=True)
        self._index, self._label, self._t0 = 0, "", time.perf_counter()

    def __iter__(self):
        for self._index, item in enumerate(self.items):
            yield item

    def start(self, label: str) -> None:
        """The run about to start (its label in the bar and in the finished-run line)."""
        self._label, self._t0 = label, time.perf_counter()
        if self._bar is not None:
            self._bar.set_description(f"{self.tag} {label}")

    def done(self, **numbers) -> None:
        """The run ended with these numbers (None prints as '-')."""
        text = {k: "-" if v is None else f"{v:.2f}" for k, v in numbers.items()}
        if self._bar is not None:
            self._bar.set_postfix(text)
            self._bar.update(1)
            return
        shown = " ".join(f"{k} {v}" for k, v in text.items())
        print(f"[{self.tag}] run {self._index + 1}/{len(self.items)} {self._label}: {shown} "
              f"({time.perf_counter() - self._t0:.0f} s)", flush=True)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
