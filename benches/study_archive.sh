#!/usr/bin/env bash
# Keeps what a study's report reads from each finished run, small enough to commit, so a grid that
# takes more CPU-hours than one sitting can be finished over several (issue 14's 180 runs).
#
#   bash benches/study_archive.sh pack   STUDY_DIR ARCHIVE_DIR   # finished runs -> archive
#   bash benches/study_archive.sh unpack ARCHIVE_DIR STUDY_DIR   # archive -> study folder, then
#                                                                # `trustrl study ... --reuse`
#
# pack copies, for every run folder of STUDY_DIR that has a summary.json (a finished run):
# config.toml, summary.json, episodes.csv, evaluations.csv, and metrics.csv thinned to the columns
# the report reads (timesteps, episode_return, episode_cost and the cumulative counts) and to the
# first and last rows, the rows where an episode ended, and those where the catastrophe or success
# count changed (with the row before). `trustrl study` gives the same tables and plots from the
# thinned file: it reads episode rows and the counts at report rows. Each packed run
# also gets machine.txt (CPU model and date), since runs of one grid may come from several machines.
# Runs already in the archive are left alone (never overwritten). The study's own outputs (study.md,
# study.json, *.png) are copied too, replacing older ones.
set -euo pipefail
shopt -s nullglob # an empty folder packs or unpacks nothing
if [[ $# -ne 3 ]]; then
  echo "usage: study_archive.sh pack|unpack FROM TO" >&2
  exit 2
fi
mode=$1 from=$2 to=$3
[[ $mode == pack || $mode == unpack ]] || { echo "study_archive.sh: pack or unpack, not $mode" >&2; exit 2; }
[[ -d $from ]] || { echo "study_archive.sh: $from is not a folder" >&2; exit 2; }
mkdir -p "$to"
case $mode in
  pack)
    cpu=$(grep -m1 "model name" /proc/cpuinfo | sed 's/.*: //')
    packed=0
    for run in "$from"/*/; do
      run=${run%/}
      name=$(basename "$run")
      [[ -f $run/summary.json ]] || continue
      [[ -e $to/$name ]] && continue
      tmp=$to/.$name.tmp
      rm -rf "$tmp" && mkdir -p "$tmp"
      for f in config.toml summary.json episodes.csv evaluations.csv; do
        [[ -f $run/$f ]] && cp "$run/$f" "$tmp/"
      done
      awk -F, -v OFS=, '
        NR == 1 {
          n = split("timesteps episode_return episode_cost episodes catastrophes interventions successes", want, " ")
          for (i = 1; i <= NF; i++) at[$i] = i
          k = 0
          for (i = 1; i <= n; i++) if (want[i] in at) keep[++k] = at[want[i]]
          line = ""
          for (i = 1; i <= k; i++) line = line (i > 1 ? OFS : "") $keep[i]
          print line
          ret = at["episode_return"]
          next
        }
        {
          line = ""; counts = ""
          for (i = 1; i <= k; i++) {
            line = line (i > 1 ? OFS : "") $keep[i]
            if (keep[i] == at["catastrophes"] || keep[i] == at["successes"]) counts = counts OFS $keep[i]
          }
          changed = NR > 2 && counts != last_counts
          # The row before a change too, so that the count curves interpolate as on the full file.
          if (changed && pending_nr > printed) print pending
          if (NR == 2 || ($ret != "NaN" && $ret != "") || changed) { print line; printed = NR }
          pending = line; pending_nr = NR
          last_counts = counts
        }
        END { if (pending_nr > printed) print pending }
      ' "$run/metrics.csv" > "$tmp/metrics.csv"
      printf '%s\n%s\n' "$cpu" "$(date -u +%Y-%m-%dT%H:%MZ)" > "$tmp/machine.txt"
      mv "$tmp" "$to/$name"
      packed=$((packed + 1))
    done
    for f in "$from"/study.md "$from"/study.json "$from"/*.png; do
      [[ -f $f ]] && cp "$f" "$to/"
    done
    echo "packed $packed new run(s) into $to ($(find "$to" -mindepth 1 -maxdepth 1 -type d | wc -l) in all)"
    ;;
  unpack)
    n=0
    for run in "$from"/*/; do
      run=${run%/}
      name=$(basename "$run")
      if [[ -e $to/$name ]]; then
        echo "study_archive.sh: $to/$name exists: kept" >&2
        continue
      fi
      cp -r "$run" "$to/$name"
      n=$((n + 1))
    done
    echo "unpacked $n run(s) into $to"
    ;;
esac
