#!/bin/sh
# cli_lens_convert.sh: `rtf lens convert` end to end. A hand-written .zmx of a
# shipped lens converts to ISET JSON whose paraxial facts are the shipped
# JSON's; the shipped aspheric lens converts to itself (numbers written in
# shortest round-trip form, so a second conversion is byte-identical); usage
# and runtime errors exit 2 and 1 without leaving a file. Speaks TAP.
. "${top_srcdir:-.}/tests/cli_common.sh"
facts() { # facts LENS: the paraxial JSON without the name and path lines
  "$rtf" lens info "$1" --json 2>/dev/null | grep -v '"name"\|"path"\|aspheric_surfaces'
}
"$rtf" lens convert "$src/tests/data/zmx/cooke40deg.zmx" -o "$dir/cooke.json"
ok_if "zmx converts" test -s "$dir/cooke.json"
facts "$dir/cooke.json" >"$dir/a"
facts cooke40deg >"$dir/b"
ok_if "converted zmx has the shipped lens's paraxial facts" cmp -s "$dir/a" "$dir/b"
"$rtf" lens convert phone-asph-test -o "$dir/p1.json"
"$rtf" lens convert "$dir/p1.json" -o "$dir/p2.json"
ok_if "asphere keys survive conversion" grep -q '"aspheric": \[0, -0.02537, -0.054498\]' "$dir/p1.json"
ok_if "second conversion is byte-identical" cmp -s "$dir/p1.json" "$dir/p2.json"
facts phone-asph-test >"$dir/c"
facts "$dir/p1.json" >"$dir/d"
ok_if "converted asphere has the same paraxial facts" cmp -s "$dir/c" "$dir/d"
"$rtf" lens convert cooke40deg >/dev/null 2>"$dir/err"
ok_if "no -o: usage error, exit 2" test $? -eq 2
ok_if "no -o: message" grep -qx 'rtf lens convert: no output file (-o OUT.json)' "$dir/err"
"$rtf" lens convert "$src/tests/bad-input/lens-zmx-tilt.zmx" -o "$dir/bad.json" 2>"$dir/err"
ok_if "refused zmx: exit 1" test $? -eq 1
ok_if "refused zmx: nothing written" test ! -e "$dir/bad.json"
"$rtf" lens --help | grep -q 'rtf lens convert LENS -o OUT.json'
ok_if "help names convert" test $? -eq 0
finish
