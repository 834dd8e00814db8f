"""The results of the studies, typed: :class:`SweepResult` (``run_sweep``), :class:`ParetoResult`
(``run_pareto``) and :class:`SearchResult` (``run_search``).

Each is the summary the study writes as its JSON file, held in one class that says what it
holds (:attr:`StudyResult.REQUIRED`), reads a file back (:meth:`StudyResult.from_dict`, old keys
renamed), prints itself (:meth:`format_table`: the command line only prints it), tabulates itself
(:meth:`to_dataframe`) and draws itself (:meth:`plot`). They are mappings too (a ``dict``
subclass), so that ``result["rows"]`` and ``json.dumps(result)`` work as the summaries always
did.
"""

from __future__ import annotations

from pathlib import Path

from damper_casadi.errors import DamperCasadiError


class StudyResult(dict):
    """A study's summary (see the module docstring); subclasses say what it must hold."""

    #: the keys a summary of this kind must hold (checked by :meth:`from_dict`)
    REQUIRED: tuple = ()
    KIND = "study"

    @classmethod
    def from_dict(cls, d: dict, where: str = "summary"):
        """The result from its JSON data (a study's ``.json`` file); rows of files written by 0.2
        and before are read with today's keys (:func:`~damper_casadi.fit.result.old_result_keys`).

        Parameters
        ----------
        d : dict
            The data.
        where : str
            What names it in an error.

        Raises
        ------
        DamperCasadiError
            A key a summary of this kind holds is missing."""
        from damper_casadi.fit.result import old_result_keys

        if not isinstance(d, dict):
            raise DamperCasadiError(f"{where}: a {cls.KIND} summary is a table, not {type(d).__name__}")
        missing = [k for k in cls.REQUIRED if k not in d]
        if missing:
            raise DamperCasadiError(f"{where}: not a {cls.KIND} summary (it has no {', '.join(missing)})")
        out = dict(d)
        if isinstance(out.get("rows"), list):
            out["rows"] = [old_result_keys(r) for r in out["rows"]]
        return cls(out)

    def to_dict(self) -> dict:
        """The summary as JSON-ready data (what the study wrote)."""
        return dict(self)

    def to_dataframe(self):
        """The summary as a pandas DataFrame (:func:`damper_casadi.tables.to_dataframe`)."""
        from damper_casadi.tables import to_dataframe

        return to_dataframe(dict(self))

    def format_table(self) -> str:
        """The summary as the command line prints it."""
        raise NotImplementedError

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.get('name') or self.get('problem') or self.get('search')!r}, " \
               f"{len(self.get('rows') or self.get('screen') or [])} rows)"


class SweepResult(StudyResult):
    """A design sweep's summary: its points' optima (``rows``), counts and the files written."""

    REQUIRED = ("name", "points", "succeeded", "failed", "rows")
    KIND = "sweep"

    def format_table(self, dimensions: int | None = None) -> str:
        """One line per point: its inputs, status and objective.

        Parameters
        ----------
        dimensions : int, optional
            How many of a row's first columns (after ``point``) are the swept inputs
            (default: the summary's ``dimensions``)."""
        from damper_casadi.studies.batch import row_objective

        dims = self.get("dimensions")
        n = dimensions if dimensions is not None else (len(dims) if isinstance(dims, list) else 1)
        out = self.get("out")
        files = ", ".join(str(Path(out) / f) if out else f for f in self.get("files", []))
        lines = [f"sweep {self['name']}: {self['succeeded']}/{self['points']} points solved; wrote {files}"]
        for r in self["rows"]:
            inputs = ", ".join(f"{k}={r[k]:.5g}" if isinstance(r[k], float) else f"{k}={r[k]}"
                               for k in list(r)[1:1 + n])
            lines.append(f"  {r['point']:>3}  {inputs:<40} {r['status']:<18} {row_objective(r)}")
        return "\n".join(lines)

    def plot(self, path=None):
        """The sweep's figure as the study drew it (``sweep.png`` in its folder)."""
        return _figure(self, "sweep.png", path)


class ParetoResult(StudyResult):
    """A Pareto front's summary: its points (``rows``: both terms, the design, dominance)."""

    REQUIRED = ("problem", "labels", "units", "points", "converged", "rows")
    KIND = "Pareto front"

    def format_table(self) -> str:
        """The front, a line per point: both terms, status, dominated or a duplicate design."""
        la, lb = self["labels"]
        ua, ub = self["units"]
        out = self.get("out")
        files = ", ".join(str(Path(out) / f) if out else f for f in self.get("files", []))
        lines = [f"pareto front: {self['converged']}/{self['points']} points converged, "
                 f"{self.get('non_dominated', '?')} non-dominated; wrote {files}",
                 f"  {'point':>5}  {la + ' [' + ua + ']':>22}  {lb + ' [' + ub + ']':>24}  status"]
        for r in self["rows"]:
            mark = f"  (the design of point {r['duplicate_of']})" if r.get("duplicate_of") is not None else \
                "  (dominated)" if r.get("dominated") else ""
            lines.append(f"  {r['point']:>5}  {r[la]:>22.6g}  {r[lb]:>24.6g}  {r['status']}{mark}")
        return "\n".join(lines)

    def plot(self, path=None):
        """The front's figure as the study drew it (``pareto.png`` in its folder)."""
        return _figure(self, "pareto.png", path)


class SearchResult(StudyResult):
    """A topology search's report: the screen of every network and the short list's lap fits."""

    REQUIRED = ("search", "measure", "measure_unit", "screen")
    KIND = "search"

    def format_table(self) -> str:
        """The ranked report (:func:`damper_casadi.studies.search_report.format_report`)."""
        from damper_casadi.studies.search_report import format_report

        return format_report(dict(self))

    def plot(self, path=None):
        """The gains of the screen and the lap fits (:func:`~damper_casadi.studies.search_report.plot_gains`).

        Parameters
        ----------
        path : str or Path, optional
            Where to write it (default: the search's own ``<name>_gains.png``)."""
        from damper_casadi.studies.search_report import plot_gains

        target = Path(path) if path is not None else Path(f"{self['search']}_gains.png")
        plot_gains(dict(self), target)
        return target


def _figure(result: StudyResult, name: str, path):
    """The figure a study wrote into its folder, copied to ``path`` where given (its path)."""
    out = result.get("out")
    src = Path(out) / name if out else None
    if src is None or not src.is_file():
        raise DamperCasadiError(f"{result.KIND} summary: its figure {name} is not in its folder "
                                f"({out or 'none recorded'}); run the study with --out to draw it")
    if path is None:
        return src
    import shutil

    shutil.copyfile(src, path)
    return Path(path)
