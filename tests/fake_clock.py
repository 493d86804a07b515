"""A stand-in for ``time`` whose ``perf_counter`` advances 1 s per reading (for ``runner.time``); tests set
``OneSecondPerReading.now = -1.0`` before a use, so the first reading is 0."""

from __future__ import annotations


class OneSecondPerReading:
    now = -1.0

    @classmethod
    def perf_counter(cls):
        cls.now += 1.0
        return cls.now
