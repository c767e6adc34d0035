"""``cyclerkit characterise``: from pulse/rest, HPPC or GITT tests at one or more
temperatures to SOC- and temperature-dependent 2-RC tables (METHOD.md §1-4).

Pipeline
--------
1. **Read and group.**  Each input (a path, ``(path, record)`` for multi-record
   files, or an already-read ``DataFrame`` / ``(DataFrame, RecordMetadata)``)
   is read with :func:`cyclerkit.read`.  Its temperature is the mean of the
   measured cell temperature over the test (first column present of
   :data:`cyclerkit.schema.TEMPERATURE_PREFERENCE`), or the user's
   ``temperatures_C`` (one per input, or one for all).  Inputs within
   ``group_tolerance_K`` of each other are one test: they are concatenated in
   time (ordered by start time where known; time, step numbers and charge
   counters continued).
2. **Per test** (one per temperature): :func:`segment.segment_steps`,
   :func:`protocol.detect_protocol`, :func:`soc.estimate_capacity`,
   :func:`soc.soc_trace`, :func:`ocv.ocv_points`, :func:`resistance.r0_points`,
   :func:`rc_fit.fit_all` (lmfit relaxation fits), :func:`.pulse_sets.fit_pulse_sets`
   (the ECM simulated over each whole pulse set), :func:`arx.fit_all` (linear ARX, only
   with ``arx=True``),
   :func:`spectrum.step_spectra`.  The capacity used for SOC everywhere is the
   user's, else the estimate of the test nearest 25 degC (so SOC is on one
   scale at all temperatures); each test's own estimate is reported.
   With ``anchor="voltage_limits"`` (default) SOC 1 and 0 are then put where the
   OCV reaches the highest and lowest voltage of the tests
   (:func:`.ends.voltage_limit_ends`: the charge left after the CV end from its
   current tail, the charge left at the loaded cut-off from the loaded slope),
   each test anchored at its steeper end, and the capacity is the charge
   between them; without a bottom anchor, SOC 0 is the deepest discharge seen.
3. **Tables** on a SOC grid (default 0.05..0.95 step 0.05; ``soc_grid="measured"``
   uses the measured OCV points): OCV branches (PCHIP, :func:`ocv.ocv_table`),
   hysteresis, R0 (charge / discharge / mean of the two), R1, C1, tau1, R2, C2,
   tau2, fit RMSE, measured bandwidth and the model's.  Point values are
   interpolated linearly in SOC between measured points (near-duplicates
   merged, inverse-variance weighted where standard errors exist;
   :func:`.grid.points_to_grid`, :func:`.table.build_table`).  The OCV
   knees next to the ends (10 % between rests where the curve bends most) come
   from the IR-corrected loaded voltage of the CC step joining the rests, with
   the fitted R0 / RC over-potential (:func:`.pseudo_ocv.loaded_pseudo_ocv`, flagged
   ``ocv_from_loaded_curve``); a branch not measured at a SOC is derived from
   the other with the nearest measured hysteresis (``ocv_branch_derived``); a grid point
   up to ``max_extrapolation`` outside the measured range takes the nearest
   value and is flagged ``extrapolated``; further out the value is NaN (null in
   parameters.json = not measurable).  RC fits with a parameter at a bound are
   used only where no unbounded fit exists, and every row carries ``at_bound``
   (the bounded parameters of the fits it was built from), ``n_*`` counts and
   the fit RMSE.
4. **Arrhenius** (:mod:`cyclerkit.characterisation.arrhenius`) across the tests for R0, R1, R2
   (global Ea and per SOC; Tref = ``t_ref_C``) when there are two or more
   temperatures (``require_arrhenius=True`` turns a single temperature into a
   :class:`DataError`).  Then each R0 point and RC fit is referred from the cell
   temperature measured at it to its test's temperature with the fitted Ea
   (:func:`.temperatures.temperature_correct`), and tables and Arrhenius are refitted once.
5. **Thermal** (:mod:`cyclerkit.characterisation.thermal`) from each test with a cell temperature,
   heat ``I^2 R0 + sum Vk^2/Rk`` from the fitted model simulated on the measured
   current (``I (V - OCV)`` if no model can be built); identifiable results
   combined by inverse variance.
6. **Validation**: the fitted :class:`cyclerkit.cell.ecm.CellModel` (SOC- and
   temperature-dependent, with the thermal model where identified) is simulated
   on the whole measured current of each input file; voltage RMSE and max error
   (mV).  Logging gaps that skip charge (Panasonic HPPC) and the end of each
   long rest (RC relaxed) restart the simulation at the SOC of the measured
   record, so coulomb-count drift does not accumulate over a 20 h test.

Bad input (no rests, no pulses, pulses too short for the sampling, nothing to
fit) raises :class:`DataError` naming the file and what the data would need;
``partial=True`` returns what could be done, with the problems in
``result.flags``.
"""
from __future__ import annotations

from pathlib import Path
from typing import Callable, Sequence

import numpy as np
import pandas as pd

from . import spectrum as _spectrum
from .._progress import ProgressCallback, report
from ..errors import DataError
from .analysis import TestAnalysis
from .ends import anchor_voltage_limits, common_capacity
from .grid import table_grid
from .inputs import as_items, check_arguments, group_tests, per_input_temperatures, read_inputs
from .result import CharacterisationResult
from .table import build_table, check_table
from .temperatures import fit_arrhenius_all, fit_thermal_all, model_heat_fn, temperature_correct
from .thermal import not_identifiable
from .validation import validate as run_validation


def _where(test: TestAnalysis) -> str:
    """The files and temperature of *test*, as its flags name them."""
    return f"{', '.join(Path(f).name for f in test.files)} ({test.temperature_C:.1f} degC)"


def _stage(test: TestAnalysis, name: str, partial: bool, fn, *args, **kw):
    """Run one analysis stage; under partial, record a DataError as a flag and return None."""
    try:
        return fn(*args, **kw)
    except DataError as exc:
        msg = f"{_where(test)}: {name}: {exc}"
        if not partial:
            raise DataError(msg) from exc
        test.flags.append(msg)
        return None


def _no_step(stage: str) -> None:
    return None


def analyse_test(test: TestAnalysis, *, capacity_Ah: float | None, n_rc: int, partial: bool,
                 spectrum_threshold: float = _spectrum.DEFAULT_THRESHOLD) -> TestAnalysis:
    """Stage 2a for one test, in place: segmentation, protocol and capacity
    (*capacity_Ah*, Ah, is the user's where given)."""
    from . import protocol, segment, soc
    df = test.df
    test.steps = _stage(test, "segmentation", partial, segment.segment_steps, df)
    if test.steps is None:
        return test
    test.protocol = _stage(test, "protocol", partial, protocol.detect_protocol, test.steps)
    test.capacity = _stage(test, "capacity", partial, soc.estimate_capacity, df, test.steps,
                           capacity_Ah=capacity_Ah)
    return test


def analyse_soc(test: TestAnalysis, capacity_Ah: float, eta: float, *, partial: bool,
                soc0: float | None = None, step: Callable[[str], None] = _no_step) -> TestAnalysis:
    """Stage 2b, in place: SOC trace (coulomb counting with *capacity_Ah*, Ah, and
    coulombic efficiency *eta*, :func:`soc.soc_trace`) and the OCV points;
    *soc0* (fraction) is the SOC of the first row where the user knows it.
    *step(name)* is called after each (``"SOC"``, ``"OCV"``)."""
    from . import ocv, soc
    df, steps = test.df, test.steps
    test.soc = _stage(test, "SOC", partial, soc.soc_trace, df, capacity_Ah, coulombic_efficiency=eta,
                      steps=steps, anchor="auto" if soc0 is None else float(soc0))
    step("SOC")
    if test.soc is None:
        return test
    test.soc = np.asarray(test.soc, float)
    moves = soc.unlogged_soc_moves(df, steps)
    if moves:
        row, gap_s, v0, v1 = moves[0]
        test.flags.append(
            f"{_where(test)}: SOC: {len(moves)} "
            f"unlogged gap(s) across which the rest voltage moved (first: {gap_s / 3600:.3g} h before row {row}, "
            f"{v0:.3f} -> {v1:.3f} V) and no capacity counter gives the charge: the SOC counted after them is "
            "not the cell's, so the tables' SOC axis is not either; characterise each part alone with its own "
            "--soc0, or give a record with the charge between the parts logged")
    test.ocv_points = _stage(test, "OCV points", partial, ocv.ocv_points, df, steps, test.soc)
    step("OCV")
    return test


def analyse_soc_dependent(test: TestAnalysis, *, n_rc: int, partial: bool, spectrum_threshold: float,
                          step: Callable[[str], None] = _no_step, capacity_Ah: float | None = None,
                          arx_fits: bool = False) -> TestAnalysis:
    """Stage 2c, in place: everything else that depends on SOC: R0, RC (lmfit, with the
    1-RC refits of short rests), ARX, spectra.  *step(name)* is called after each
    (``"R0"``, ``"RC fits"``, ``"spectra"``)."""
    from . import arx, rc_fit, resistance
    df, steps, s = test.df, test.steps, test.soc
    test.r0_points = _stage(test, "R0 points", partial, resistance.r0_points, df, steps, s)
    step("R0")
    fitted = _stage(test, "RC fits (lmfit)", partial, rc_fit.fit_all_detailed, df, steps, s, n_rc=n_rc)
    if fitted is not None:
        test.rc_fits, test.rc_fit_objects = fitted
    if test.rc_fits is not None and n_rc >= 2:
        test.fast_fits = rc_fit.fast_pair_fits(df, steps, test.rc_fits, n_rc)
    if test.ocv_points is not None and len(test.ocv_points):
        from . import pulse_sets
        sets = _stage(test, "RC fits (pulse sets)", True, pulse_sets.fit_pulse_sets, df, steps, s,
                      test.ocv_points, n_rc=n_rc, capacity_Ah=capacity_Ah, r0_points=test.r0_points,
                      rc_fits=test.rc_fits)
        if sets is not None:
            test.set_fits, test.set_fit_objects = sets
            test.set_ocv_curves = pulse_sets.set_ocv_curves(df, steps, s, test.ocv_points, test.set_fit_objects)
    if arx_fits:
        test.arx_fits = _stage(test, "RC fits (ARX)", True, arx.fit_all, df, steps, s, n_rc=n_rc)
    step("RC fits")
    v = df["voltage_volt"].to_numpy(dtype=float)
    res = np.nanmin(np.diff(np.unique(np.round(v[:100000], 7)))) if len(v) > 2 else 0.0
    test.spectra = _stage(test, "spectrum", True, _spectrum.step_spectra, df, steps, s,
                          threshold=spectrum_threshold, min_amplitude_V=5 * max(res, 1e-5))
    step("spectra")
    return test


def _voltage_limits(tests: list[TestAnalysis]) -> tuple[float, float]:
    """Lowest and highest voltage (V) over the tests, rounded to 0.1 mV.  Samples below half
    the record's median voltage are not the cell's (a channel logged while open: the
    Panasonic 18650PF files hold -0.6 mV samples) and are left out."""
    lo, hi = [], []
    for t in tests:
        v = t.df["voltage_volt"].to_numpy(float)
        v = v[np.isfinite(v)]
        if v.size:
            v = v[v > 0.5 * float(np.median(v))]
        if not v.size:
            continue
        lo.append(np.nanmin(v))
        hi.append(np.nanmax(v))
    vmin, vmax = float(np.min(lo)), float(np.max(hi))
    return round(vmin, 4), round(vmax, 4)


def _current_dependence_or_pooled(result: CharacterisationResult, with_cd: list[TestAnalysis], base_flags: list[str],
                                  assemble: Callable[[list[str], "_Tracker"], CharacterisationResult]
                                  ) -> CharacterisationResult:
    """The current dependence is kept only where it describes the pulse sets: the tests are
    assembled again with every pulse pooled into the tables and no factors; per test the
    pooled model wins when its pulse-set validation RMSE is lower by 10 % or more (a mixed
    choice is assembled a third time)."""
    def rmse(r: CharacterisationResult, t: TestAnalysis) -> float:
        v = r.validation
        if "rmse_pulses_mV" not in v.columns:
            return float("nan")
        x = v[np.isclose(v["temperature_C"].to_numpy(float), t.temperature_C)]["rmse_pulses_mV"].to_numpy(float)
        x = x[np.isfinite(x)]
        return float(np.mean(x)) if x.size else float("nan")

    def pool(t: TestAnalysis) -> None:
        for name in ("r0_points", "rc_fits", "set_fits"):
            if getattr(t, f"{name}_all", None) is not None:
                setattr(t, name, getattr(t, f"{name}_all"))
        t.current = None
    kept = {id(t): (t.current, t.r0_points, t.rc_fits, t.set_fits, list(t.flags), t.table) for t in with_cd}
    with_rmse = {id(t): rmse(result, t) for t in with_cd}
    for t in with_cd:
        pool(t)
    notes = {n for t in with_cd for n in kept[id(t)][0].notes}
    quiet = _Tracker(None, 1, validate=True, thermal=False)
    pooled = assemble([f for f in base_flags if f not in notes], quiet)
    msgs, keep_cd = [], []
    for t in with_cd:
        a, b = with_rmse[id(t)], rmse(pooled, t)
        if np.isfinite(a) and np.isfinite(b) and b < 0.9 * a:
            msgs.append(f"{t.label}: current dependence measured ({'; '.join(kept[id(t)][0].notes)}) but not "
                        f"written: the model without it describes the pulse sets better ({b:.3g} vs {a:.3g} mV RMSE "
                        "over the pulse sets), so every pulse is pooled into the tables")
        else:
            keep_cd.append(t)
            msgs.append(f"{t.label}: current dependence written: it describes the pulse sets at least as well as "
                        f"the model without it ({a:.3g} vs {b:.3g} mV RMSE over the pulse sets)")
    if len(keep_cd) == len(with_cd):
        for t in with_cd:
            t.current, t.r0_points, t.rc_fits, t.set_fits, t.flags[:], t.table = kept[id(t)]
        out = result
    elif not keep_cd:
        out = pooled
    else:
        for t in keep_cd:
            t.current, t.r0_points, t.rc_fits, t.set_fits = kept[id(t)][:4]
        keep_notes = {n for t in keep_cd for n in t.current.notes}
        out = assemble([f for f in base_flags if f not in notes or f in keep_notes], quiet)
    out.flags.extend(msgs)
    return out

def _fit_current_factors(result: CharacterisationResult, with_cd: list[TestAnalysis], partial: bool) -> None:
    """Refit each test's current factors on its pulse sets with the table model fixed
    (:mod:`.current_fit`) and validate again (the tables do not depend on the factors)."""
    from .current_fit import apply_set_factors, fit_set_factors
    changed = False
    for t in with_cd:
        fits = fit_set_factors(result, t, t.current)
        if apply_set_factors(t.current, fits):
            changed = True
            before = np.sqrt(np.mean([f.rmse_before_mV ** 2 for f in fits]))
            after = np.sqrt(np.mean([f.rmse_after_mV ** 2 for f in fits]))
            note = (f"{t.label}: current factors fitted on {len(fits)} pulse sets by simulating the table model "
                    f"(RMSE over them {before:.3g} -> {after:.3g} mV)")
            t.current.notes.append(note)
            result.flags.append(note)
    if changed:
        run_validation(result, partial)


#: Stages reported per input file through ``progress`` (validation only when run).
TEST_STAGES = ("segmentation", "SOC", "OCV", "R0", "RC fits", "spectra", "tables", "validation")


class _Tracker:
    """Turns the pipeline's stages into ``progress(label, done, total)`` calls.

    A unit is one stage of one input file (a test of three files counts three
    per stage), plus one for Arrhenius and one for the thermal fit, so *total*
    is known before the first file is read.  :meth:`stage` reports a test at a
    stage, counting the stages it skipped (a failed stage under ``partial``)
    on the way, so *done* only grows and ends at *total*.
    """

    def __init__(self, progress: ProgressCallback | None, n_files: int, *, validate: bool, thermal: bool):
        self.progress = progress
        self.stages = TEST_STAGES if validate else TEST_STAGES[:-1]
        self.total = n_files * (1 + len(self.stages)) + 1 + int(thermal)
        self.done = 0
        self._reached: dict[int, int] = {}

    def _report(self, label: str, units: int) -> None:
        self.done = min(self.done + units, self.total)
        report(self.progress, label, self.done, self.total)

    def start(self) -> None:
        report(self.progress, "start", 0, self.total)

    def read(self, name: str) -> None:
        self._report(f"read {Path(name).name}", 1)

    def stage(self, test: TestAnalysis, name: str) -> None:
        """*test* has finished stage *name* (and every stage before it)."""
        k = self.stages.index(name) + 1
        before = self._reached.get(id(test), 0)
        if k > before:
            self._reached[id(test)] = k
            self._report(f"{test.label}: {name}", (k - before) * len(test.files))

    def step_for(self, test: TestAnalysis) -> Callable[[str], None]:
        return lambda name: self.stage(test, name)

    def once(self, name: str) -> None:
        self._report(name, 1)

    def finish(self) -> None:
        if self.done < self.total:
            self._report("done", self.total - self.done)


def _quiet_numpy(fn):
    """Silence numpy's floating-point chatter (empty-slice means, NaN-only
    medians) inside the pipeline: every such case is handled and flagged in
    the result, and the warnings only confuse a reader of the CLI output."""
    import functools
    import warnings

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", category=RuntimeWarning,
                                    message=r"(Mean of empty slice|All-NaN slice|invalid value|overflow|"
                                            r"divide by zero|Degrees of freedom)")
            with np.errstate(all="ignore"):
                return fn(*args, **kwargs)
    return wrapper


@_quiet_numpy
def characterise(paths: Sequence | str | Path | pd.DataFrame, *, capacity_Ah: float | None = None,
                 temperatures_C: Sequence[float] | float | None = None, n_rc: int = 2,
                 soc_grid: Sequence[float] | str | None = None, partial: bool = False, tz: str = "UTC",
                 t_ref_C: float = 25.0, require_arrhenius: bool = False, validate: bool = True,
                 thermal: bool = True, group_tolerance_K: float = 3.0, max_extrapolation: float = 0.05,
                 spectrum_threshold: float = _spectrum.DEFAULT_THRESHOLD,
                 anchor: str = "voltage_limits", soc0: float | None = None, arx: bool = False,
                 progress: ProgressCallback | None = None) -> CharacterisationResult:
    """Characterise a cell from one or more test files (the stages are in the module docstring).

    Parameters
    ----------
    paths : path, DataFrame, or a sequence of them
        The tests: file paths (``"file.mat#record"`` or ``(path, record)`` for
        multi-record files), canonical DataFrames, or ``(DataFrame,
        RecordMetadata)`` pairs; one test per temperature, several inputs at
        one temperature (within *group_tolerance_K*) are one test,
        concatenated in time.
    capacity_Ah : float, optional
        Cell capacity (Ah) for the SOC scale; kept as given.  Default: the
        full-discharge estimate of the test nearest *t_ref_C*
        (:func:`soc.estimate_capacity`), re-anchored at the voltage limits
        (see *anchor*).
    temperatures_C : float or sequence of float, optional
        Test temperature (degC) of each input, or one for all.  Default: the
        mean of the measured temperature column (cell surface first, see
        :data:`cyclerkit.schema.TEMPERATURE_PREFERENCE`); a single input
        without one is taken as 25 degC (flagged).
    n_rc : {1, 2, 3}
        Number of RC pairs of the model.
    soc_grid : sequence of float, "measured" or None
        SOC grid of the tables (fractions, 0..1).  ``None`` (default): 0.05 ..
        0.95 step 0.05 plus the measured OCV points beyond it and SOC 0 / 1
        where the data reach them; ``"measured"``: the SOC of the measured OCV
        points (rounded to 0.01).
    partial : bool
        Return what could be done, with the problems in ``result.flags``,
        instead of raising :class:`DataError` at the first stage the data
        cannot support.
    tz : str
        IANA time zone (e.g. ``"Europe/Berlin"``) of naive timestamps in the files.
    t_ref_C : float
        Reference temperature (degC) of the Arrhenius fits; the test nearest
        it gives the common capacity.
    require_arrhenius : bool
        Raise :class:`DataError` if no activation energy can be fitted
        (a single test temperature, or R0 not fittable across temperatures).
    validate : bool
        Simulate the fitted model on each file's measured current and report
        the voltage error (``result.validation``, mV).
    thermal : bool
        Fit the lumped thermal model (heat capacity J/K, thermal resistance
        K/W) from the measured cell temperature.
    group_tolerance_K : float
        Inputs whose temperatures differ by at most this much (K) from a
        group's mean are one test.
    max_extrapolation : float
        SOC distance (fraction) beyond the outermost measured point within
        which a table value takes the nearest measured one (flagged
        ``extrapolated``); further out it is NaN (null in parameters.json).
        Also the largest SOC extrapolation of the voltage-limit anchoring.
    spectrum_threshold : float
        Normalised amplitude (fraction of the spectrum's value at 0 Hz, 0..1)
        below which the amplitude spectrum of a relaxation has fallen at the
        bandwidth (Hz; measured and of the fitted model, :mod:`.spectrum`;
        default 0.1, the paper's).
    anchor : {"voltage_limits", "cycler"}
        SOC scale: ``"voltage_limits"`` puts SOC 1 and 0 where the OCV reaches
        the highest and lowest voltage of the tests (the charge left beyond the
        end of the CV charge and the loaded cut-off extrapolated, see
        :func:`.ends.voltage_limit_ends`), and the capacity is the charge
        between them (of the test nearest *t_ref_C*; a user capacity is kept);
        ``"cycler"`` keeps :func:`soc.soc_trace` (SOC 1 at the end of the CV
        charge) and the full-discharge capacity.
    soc0 : float, optional
        SOC (fraction, 0..1) of the first row of every file, for records that
        never reach a full or an empty state (no CV charge, no discharge to the
        cut-off); the SOC is then not re-anchored at the voltage limits.
    arx : bool
        Also identify every pulse/rest by linear least squares on the ARX form of the
        discretised ECM (:mod:`.arx`, the paper's method), reported beside the lmfit fits in
        ``pulses_<T>.csv`` (``method = "arx"``).  Off by default: on cycler data (1 mV
        voltage resolution, rests logged coarser than pulses, a slow pair the window cannot
        settle) its poles are often complex or outside (0, 1) and where it identifies a pair it
        differs from lmfit by far more than 10 % (bundled Nissan data: a pair at 2-5 of 19-20
        rests per temperature; median |ARX / lmfit - 1| 73-77 % for tau1, 136-248 % for tau2,
        more for R1 / R2); it is reliable on uniformly and finely logged data with a settled
        relaxation (the known-truth synthetic tests).
    progress : callable, optional
        ``progress(label, done, total)`` (:data:`cyclerkit._progress.ProgressCallback`),
        called after each stage of each file (read, segmentation, SOC, OCV,
        R0, RC fits, spectra, tables, validation) and after the Arrhenius and
        thermal fits; *done* grows to *total*, which is fixed from the start.

    Returns
    -------
    CharacterisationResult

    Raises
    ------
    DataError
        Bad input (no rests, no pulses, pulses too short for the sampling,
        nothing to fit, a single temperature with *require_arrhenius*), naming
        the file and what the data would need (unless *partial*).
    """
    if n_rc not in (1, 2, 3):
        raise DataError(f"n_rc must be 1, 2 or 3 (got {n_rc})")
    check_arguments(capacity_Ah=capacity_Ah, soc0=soc0, soc_grid=soc_grid)
    items = as_items(paths)
    tl = per_input_temperatures(temperatures_C, len(items))
    track = _Tracker(progress, len(items), validate=validate, thermal=thermal)
    track.start()
    flags: list[str] = []
    # ---- 1: read, temperature per input, one test per temperature
    recs = read_inputs(items, tl, tz, flags, on_read=track.read)
    tests = group_tests(recs, group_tolerance_K)
    # ---- 2a: segmentation, protocol, capacity
    for t in tests:
        analyse_test(t, capacity_Ah=capacity_Ah, n_rc=n_rc, partial=partial)
        track.stage(t, "segmentation")
    cap, eta = common_capacity(tests, capacity_Ah, t_ref_C, partial, flags)
    # ---- 2b: SOC and OCV points; SOC 0 / 1 anchored at the OCV voltage limits
    for t in tests:
        if t.steps is not None:
            analyse_soc(t, cap, eta, partial=partial, soc0=soc0, step=track.step_for(t))
    if anchor == "voltage_limits" and soc0 is None:
        cap = anchor_voltage_limits(tests, cap, capacity_Ah is not None, t_ref_C, flags)
    # ---- 2c: everything else SOC-dependent
    for t in tests:
        if t.steps is not None and t.soc is not None:
            analyse_soc_dependent(t, n_rc=n_rc, partial=partial, spectrum_threshold=spectrum_threshold,
                                  step=track.step_for(t), capacity_Ah=cap, arx_fits=arx)
    # ---- 2d: current dependence (several C-rates per SOC level): tables at the lowest
    from .current import current_dependence, reference_only
    for t in tests:
        if t.steps is not None and t.soc is not None and t.r0_points is not None:
            t.current = current_dependence(t, n_rc, cap)
            if t.current is not None:
                reference_only(t, t.current, cap)
                flags.extend(t.current.notes)
    base_flags = list(flags)

    def assemble(flags: list[str], track: _Tracker) -> CharacterisationResult:
        """Stages 3-6 on the tests as they stand (tables, Arrhenius, thermal, validation)."""
        # ---- 3: tables
        grid = table_grid(tests, soc_grid)
        for t in tests:
            if t.steps is not None and t.soc is not None:
                t.table = build_table(t, grid, n_rc, max_extrapolation=max_extrapolation, threshold=spectrum_threshold)
                check_table(t, partial)
            track.stage(t, "tables")
        usable = [t for t in tests if t.table is not None]
        if not usable:
            raise DataError("no test could be characterised: " + "; ".join(sum((t.flags for t in tests), [])))
        # ---- 4: Arrhenius; then every point referred to its test's temperature and refitted
        arr = fit_arrhenius_all(usable, grid, n_rc, t_ref_C, require_arrhenius, flags)
        if arr and temperature_correct(usable, arr, n_rc):
            for t in usable:
                t.table = build_table(t, grid, n_rc, max_extrapolation=max_extrapolation, threshold=spectrum_threshold)
            arr = fit_arrhenius_all(usable, grid, n_rc, t_ref_C, require_arrhenius, flags)
        track.once("Arrhenius")
        # ---- 5: thermal
        vmin, vmax = _voltage_limits(usable)
        result = CharacterisationResult(tests=tests, capacity_Ah=cap, coulombic_efficiency=eta, n_rc=n_rc,
                                        soc_grid=grid, t_ref_C=t_ref_C, arrhenius=arr,
                                        thermal=not_identifiable("thermal fit not requested"),
                                        validation=pd.DataFrame(columns=["file", "temperature_C", "rmse_mV",
                                                                         "max_error_mV", "n_samples"]),
                                        voltage_limits_V=(vmin, vmax),
                                        source_files=[r.name for r in recs], flags=flags)
        if thermal:
            result.thermal = fit_thermal_all(usable, model_heat_fn(result))
            track.once("thermal")
        for t in tests:
            result.flags.extend(t.flags)
        result.flags = list(dict.fromkeys(result.flags))
        # ---- 6: validation
        if validate:
            run_validation(result, partial, on_test=lambda t: track.stage(t, "validation"))
        return result

    result = assemble(list(flags), track)
    with_cd = [t for t in tests if getattr(t, "current", None) is not None]
    if validate and with_cd and len(result.validation):
        _fit_current_factors(result, with_cd, partial)
        result = _current_dependence_or_pooled(result, with_cd, base_flags, assemble)
    track.finish()
    return result
