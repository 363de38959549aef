"""Batch studies: many ``tic3 plan`` (+ ``tic3 simulate``) cases over scenarios and swept options, on Dask.

An edge like the CLI: the stages know nothing of it. ``study`` loads and validates study files, ``cases``
expands them into cases, ``run`` runs one case (the real commands, in child processes), ``engine`` sends the
cases to a local or remote Dask cluster and writes results as they finish, ``results`` writes case folders and
DIR/results.csv/.parquet, ``report`` draws a study's plots and worst-case table. See docs/batch.md.
"""

from tic3_mav.batch.cases import Case, expand_cases
from tic3_mav.batch.engine import StudyRun, is_study_dir, run_study
from tic3_mav.batch.results import WALL_COLUMNS
from tic3_mav.batch.study import Axis, Study, StudyError, load_study

__all__ = ["WALL_COLUMNS", "Axis", "Case", "Study", "StudyError", "StudyRun", "expand_cases", "is_study_dir",
           "load_study", "run_study"]
