#!/usr/bin/env bash
# Make the working tree that travels to the device machine lean, so that the wheels need fewer calls.
# Every device call sends the tracked tree beside its carried part (64 MiB in all); the shipped policy files,
# plots and 100-robot scorecards (about 36 MB of a 48 MB tree on 2026-12-24) are read by no GPU stage, and each
# 19 MB of them costs one more wheel call (7 parts instead of 3).
#   bash tools/device_lean.sh hide [KEEP ...]   remove tracked files over 100 kB from the working tree, except
#                                               robots/, pretrained/tvae/apt_module.pt and each KEEP path
#                                               (the warm-start policy file); saved in .git/device_lean.tar
#   bash tools/device_lean.sh restore           put them back from git (the tar is only a second copy)
#   bash tools/device_lean.sh status            say whether files are hidden
# Then pack: bash tools/device_wheels.sh DIR (it sizes the parts by the files present). Restore before any
# commit: a commit with -a while files are hidden would delete them.
set -euo pipefail
root="$(git rev-parse --show-toplevel)"; cd "$root"
list=.git/device_lean.list; tar=.git/device_lean.tar
case "${1:-}" in
  hide)
    shift
    [ -e "$list" ] && { echo "files are already hidden ($list): restore first" >&2; exit 3; }
    keep=(pretrained/tvae/apt_module.pt "$@")
    for k in "${keep[@]}"; do [ -e "$k" ] || { echo "KEEP path $k does not exist" >&2; exit 2; }; done
    git ls-files -z | xargs -0 du -b 2>/dev/null | awk '$1 > 100000 {print $2}' | grep -v '^robots/' \
      | grep -v -x -F -f <(printf '%s\n' "${keep[@]}") > "$list" || true
    [ -s "$list" ] || { rm -f "$list"; echo "nothing to hide"; exit 0; }
    tar -cf "$tar" -T "$list" && xargs rm -f < "$list"
    echo "hid $(wc -l < "$list") files ($(du -b "$tar" | cut -f1) bytes); the tree now has \
$(git ls-files -z | xargs -0 du -cb 2>/dev/null | tail -1 | cut -f1) bytes" ;;
  restore)
    [ -e "$list" ] || { echo "nothing is hidden"; exit 0; }
    xargs git checkout -- < "$list" && rm -f "$list" "$tar"
    echo "restored; git status: $(git status --short | wc -l) changed paths" ;;
  status) [ -e "$list" ] && echo "hidden: $(wc -l < "$list") files" || echo "nothing is hidden" ;;
  *) echo "usage: bash tools/device_lean.sh hide [KEEP ...] | restore | status" >&2; exit 2 ;;
esac
