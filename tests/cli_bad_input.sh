#!/bin/sh
# cli_bad_input.sh: golden tests of the rtf tool on hostile files. Each line of
# tests/bad-input/CATALOGUE names a file, the exit status it must give and
# the exact stderr it must print (lines joined by " | "). The command depends
# on the file's prefix: lens-* `rtf lens info`, rays-* `rtf fit --dense 1`,
# model-* `rtf model info`, scene-* `rtf render -o -`. Files are named
# relative to tests/bad-input so that messages do not depend on the build
# folder. Speaks TAP. With RTF_BAD_INPUT_PRINT=1 it prints catalogue lines for
# what the tool does now instead (to review, never to paste unread).
. "${top_srcdir:-.}/tests/cli_common.sh"
cd "$src/tests/bad-input" || exit 99
run() { # run FILE: the tool on FILE; stderr in $dir/err, status in $got
  case $1 in
    lens-*) "$rtf" lens info "$1" ;;
    rays-*) "$rtf" fit "$1" --dense 1 -o "$dir/model.json" ;;
    model-*) "$rtf" model info "$1" ;;
    scene-*) "$rtf" render "$1" -o - ;;
    *) echo "no command for '$1'" >&2; return 99 ;;
  esac >/dev/null 2>"$dir/err"
}
joined() { awk 'NR > 1 { printf " | " } { printf "%s", $0 }' "$dir/err"; }
tab=$(printf '\t')
if [ "${RTF_BAD_INPUT_PRINT:-0}" = 1 ]; then
  for f in lens-* rays-* model-* scene-*; do run "$f"; printf '%s\t%s\t%s\n' "$f" $? "$(joined)"; done
  exit 0
fi
while IFS="$tab" read -r file want msg; do
  case $file in '#'* | '') continue ;; esac
  n=$((n + 1))
  if [ ! -f "$file" ]; then echo "not ok $n - $file: no such file"; fails=$((fails + 1)); continue; fi
  run "$file"; got=$?
  text=$(joined)
  if [ "$got" -ne "$want" ]; then
    echo "not ok $n - $file: exit $got, wanted $want"; sed 's/^/# /' "$dir/err"; fails=$((fails + 1))
  elif [ "$text" != "$msg" ]; then
    echo "not ok $n - $file: stderr differs"; echo "# got:    $text"; echo "# wanted: $msg"
    fails=$((fails + 1))
  else
    echo "ok $n - $file"
  fi
done < CATALOGUE
# Every file in the folder is in the catalogue: a hostile file nobody checks
# is a test that cannot fail.
for f in lens-* rays-* model-* scene-*; do
  n=$((n + 1))
  if cut -f1 CATALOGUE | grep -qx -- "$f"; then echo "ok $n - $f is catalogued"
  else echo "not ok $n - $f is not in CATALOGUE"; fails=$((fails + 1)); fi
done
finish
