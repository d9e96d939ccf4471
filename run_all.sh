#!/usr/bin/env bash
# DAROM main job: executes the notebooks with papermill and produces every
# figure and table of the paper's experiments.
#
#   ./run_all.sh [--preset smoke|quick|laptop|paper] [--jobs N] [--ray auto|local|HOST:PORT] [--fresh]
#                [--no-archive] [--accept-archived]
#
# quick (default) is meant to finish within 2 hours on 2 cores; smoke in minutes;
# laptop (3 training seeds, every table) in one night; paper is the paper's
# budget (7M steps per agent: GPUs and clusters).
# First `python -m darom grid` trains and evaluates every table's runs (N worker
# processes, or Ray tasks with --ray: `local` starts a Ray on this machine,
# `auto`/HOST:PORT joins a cluster; see docs/cluster.md), then the notebooks.
# Resumable: a notebook that finished is skipped by a rerun (a stamp records
# the notebook, its parameters and the darom sources; --fresh runs all again);
# training runs and evaluations are cached under runs/ by config hash (an
# interrupted training resumes from its last checkpoint). Executed notebooks
# go to outputs/<preset>/; at the end they are published (made small), the claims are checked
# (table_claims.md) and the README's results blocks regenerated, each in the preset's own folder
# (darom.results.folders): laptop, the headline: figures/, docs/tutorials/ and the README's blocks;
# quick (the default) and paper: figures/<preset>/ and outputs/<preset>/tutorials, no README block;
# smoke: all under outputs/smoke/. So the default run leaves the committed laptop results alone.
# The grid takes evaluation chunks and finished runs' records (curves, evaluations; no models) from,
# and adds them to, the committed archive figures/<preset>-episodes/ (darom.experiments.archive: named
# by the episodes and the training run's config hash), and the notebooks read it (ARCHIVE_DIR), so a
# fresh machine trains nothing to arrive at the committed tables and figures; --no-archive plays and
# trains everything here. The archive stands in only where its key (config, data, code, versions:
# darom.experiments.keys) is today's; a mismatch prints one line and is retrained or replayed, unless
# --accept-archived (then every table it feeds says so in its note). Environment: DAROM_RUNS,
# DAROM_OUTPUTS (instead of runs/ and outputs/), DAROM_NOTEBOOKS (run only these, space-separated).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
preset=quick
jobs=2
fresh=0
ray=""
use_archive=1
accept=()
while [ $# -gt 0 ]; do
  case "$1" in
    --preset) preset="${2:?--preset needs a value}"; shift 2 ;;
    --preset=*) preset="${1#*=}"; shift ;;
    --jobs) jobs="${2:?--jobs needs a value}"; shift 2 ;;
    --jobs=*) jobs="${1#*=}"; shift ;;
    --fresh) fresh=1; shift ;;
    --no-archive) use_archive=0; shift ;;
    --accept-archived) accept=(--accept-archived); export DAROM_ACCEPT_ARCHIVED=1; shift ;;
    --ray) ray="${2:?--ray needs a value: auto, local or HOST:PORT}"; shift 2 ;;
    --ray=*) ray="${1#*=}"; shift ;;
    -h|--help) sed -n '2,28p' "$0"; exit 0 ;;
    *) echo "run_all.sh: unknown option '$1' (allowed: --preset smoke|quick|laptop|paper, --jobs N, --ray auto|local|HOST:PORT, --fresh, --no-archive, --accept-archived)" >&2; exit 2 ;;
  esac
done
case "$preset" in smoke|quick|laptop|paper) ;; *)
  echo "run_all.sh: unknown preset '$preset' (allowed: smoke, quick, laptop, paper)" >&2; exit 2 ;;
esac
if ! [[ "$jobs" =~ ^[1-9][0-9]*$ ]]; then
  echo "run_all.sh: --jobs must be a positive integer, got '$jobs'" >&2; exit 2
fi
grid_backend=(--backend local)
if [ -n "$ray" ]; then
  if ! [[ "$ray" =~ ^(auto|local|(ray://)?[A-Za-z0-9_.-]+:[0-9]+)$ ]]; then
    echo "run_all.sh: --ray must be auto, local or HOST:PORT, got '$ray'" >&2; exit 2
  fi
  grid_backend=(--backend ray); [ "$ray" = local ] || grid_backend+=(--address "$ray")
fi

bash "$root/scripts/bootstrap.sh"
export OMP_NUM_THREADS="${OMP_NUM_THREADS:-1}" MPLBACKEND=Agg PYTHONHASHSEED=0
py="${DAROM_VENV:-$root/.venv}/bin/python"
nbdir="${DAROM_NOTEBOOK_DIR:-$root/notebooks}"  # tests point this at stub notebooks
out="${DAROM_OUTPUTS:-$root/outputs}/$preset"
runs="${DAROM_RUNS:-$root/runs}"
# One folder per preset (darom.results.folders): the committed figures/ hold the headline preset's
# (laptop) results and the README's and docs' blocks show them; quick and paper write figures/<preset>/
# (quick's is committed there) and no README block; smoke writes everything under outputs/smoke/.
# No preset's run overwrites another's tables or blocks.
folders="$("$py" -m darom.results.folders --preset "$preset" --root "$root" --outputs "$out")"
eval "$folders"  # sets figures, readme (empty: none), tutorials, docs
mkdir -p "$out" "$figures"
log="$out/run_all.log"
archive=()  # smoke keeps nothing: its chunks would only fill the repository
nb_archive=()  # the notebooks read the same archive: the toy runs, and the learning curves of runs not trained here
if [ "$use_archive" = 1 ] && [ "$preset" != smoke ]; then
  archive=(--archive "$root/figures/$preset-episodes"); nb_archive=(-p ARCHIVE_DIR "$root/figures/$preset-episodes")
fi
echo "[run_all] preset=$preset jobs=$jobs ray=${ray:-no} runs=$runs figures=$figures (log: $log)"

code_hash="$(cd "$root" && find darom -name '*.py' -print0 | sort -z | xargs -0 cat | sha256sum | cut -d' ' -f1)"
mkdir -p "$out/.done" "$out/.partial"
run_nb() {  # run_nb NOTEBOOK [papermill -p args...]: skipped when its stamp says it already ran so
  local nb="$1"; shift
  if [ -n "${DAROM_NOTEBOOKS:-}" ] && [[ " $DAROM_NOTEBOOKS " != *" $nb "* ]]; then return 0; fi
  local stamp="$out/.done/$nb" want
  want="$({ cat "$nbdir/$nb.ipynb"; echo "$figures $out $*"; echo "$code_hash"; } | sha256sum | cut -d' ' -f1)"
  if [ "$fresh" = 0 ] && [ -f "$out/$nb.ipynb" ] && [ "$(cat "$stamp" 2>/dev/null)" = "$want" ]; then
    echo "[run_all] $(date +%H:%M:%S) $nb: done in an earlier run, skipped (--fresh reruns it)"
    return 0
  fi
  echo "[run_all] $(date +%H:%M:%S) $nb"
  rm -f "$stamp"
  # executed into a partial file, renamed when it finished: a kill never leaves a finished-looking notebook
  "$py" -m papermill "$nbdir/$nb.ipynb" "$out/.partial/$nb.ipynb" --cwd "$nbdir" \
    -p FIGURES_DIR "$figures" -p OUTPUT_DIR "$out" --log-output "$@" 2> >(tee -a "$log" >&2)
  mv -f "$out/.partial/$nb.ipynb" "$out/$nb.ipynb"
  echo "$want" > "$stamp"
}

run_nb 00_formulation -p PRESET "$preset" -p JOBS "$jobs" ${nb_archive[@]+"${nb_archive[@]}"}
run_nb 01_environment
# every table's training runs and evaluations in one grid (cached: the notebooks below reuse them);
# a DAROM_NOTEBOOKS run does it only when it names "grid"
if [ -z "${DAROM_NOTEBOOKS:-}" ] || [[ " $DAROM_NOTEBOOKS " == *" grid "* ]]; then
  echo "[run_all] $(date +%H:%M:%S) grid (${grid_backend[*]}${archive[*]:+ ${archive[*]}})"
  "$py" -m darom grid --preset "$preset" --tables main,ablation,profiles --jobs "$jobs" --out "$runs" \
    "${grid_backend[@]}" ${archive[@]+"${archive[@]}"} ${accept[@]+"${accept[@]}"} --json 2> >(tee -a "$log" >&2) | tee "$out/grid.json"
  "$py" -c 'import json, sys; r = json.loads(open(sys.argv[1]).read().strip().splitlines()[-1])
sys.exit("[run_all] %d grid runs failed: %s" % (r["failed"], r["failed_runs"]) if r["failed"] else 0)' "$out/grid.json"
fi
# the main grid first, trained $jobs at a time; notebook 02 then shows one of its runs in detail (reused)
run_nb 03_main_results -p PRESET "$preset" -p JOBS "$jobs" -p RUNS_DIR "$runs" ${nb_archive[@]+"${nb_archive[@]}"}
run_nb 02_training -p METHOD darom-gru -p DIFFICULTY hard -p PRESET "$preset" -p RUNS_DIR "$runs" \
  ${nb_archive[@]+"${nb_archive[@]}"}
run_nb 04_ablations -p PRESET "$preset" -p JOBS "$jobs" -p RUNS_DIR "$runs" ${nb_archive[@]+"${nb_archive[@]}"}
run_nb 05_delay_profiles -p PRESET "$preset" -p JOBS "$jobs" -p RUNS_DIR "$runs" ${nb_archive[@]+"${nb_archive[@]}"}

# publish the executed notebooks, check the claims, regenerate the README's results blocks (smoke: under $out)
if [ -n "${DAROM_NOTEBOOKS:-}" ]; then
  echo "[run_all] DAROM_NOTEBOOKS=$DAROM_NOTEBOOKS: a partial run, nothing published or reported"; exit 0
fi
# (smoke: a scratch copy of the README under $out; quick, paper: no README, their claims table only)
if [ "$preset" = smoke ]; then cp "$root/README.md" "$readme"; fi
"$py" -m darom publish-notebooks "$out" "$tutorials" >/dev/null
"$py" -m darom report --preset "$preset" --figures "$figures" --tutorials "$tutorials" ${readme:+--readme "$readme"}

echo "[run_all] $(date +%H:%M:%S) done. Executed notebooks: $out/ (published: $tutorials/)"
echo "[run_all] figures and tables:"
for f in fig_scenario.png fig_delay_profiles.png fig_main_performance.png fig_main_performance.pdf \
         fig_ablation_hard.png fig_ablation_hard.pdf table_augmented_state_example.md \
         table_main_results.md table_ablation.md table_delay_profiles.md episode_scripted.gif episode_mpc.gif \
         fig_reliable_hard.png table_probability_of_improvement.md table_claims.md; do
  if [ -f "$figures/$f" ]; then echo "  $figures/$f"; else echo "  MISSING $figures/$f"; fi
done
echo "[run_all] (each table also as .csv and .tex beside its .md)"
