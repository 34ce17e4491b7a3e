#!/usr/bin/env bash
# capture.sh BIN OUT: every command's outputs into OUT/ (stdout/stderr logged)
# An identity check for refactors: run it with the binary before and after,
# then `python3 same.py BEFORE AFTER` compares every output (.vdb voxel values,
# activity and metadata without the file UUID; text with timings masked;
# other files byte for byte). Only the binary path, timings and comments
# that changed may differ.
set -u
BIN=$(realpath "$1"); OUT=$2; rm -rf "$OUT"; mkdir -p "$OUT"; HERE=$(dirname "$(realpath "$0")"); mkdir -p "$OUT"; (cd "$OUT" && "$BIN" scene > default_scene.toml && /usr/bin/python3 "$HERE/mkscenes.py" && /usr/bin/python3 "$HERE/mkforeign.py")
cd "$OUT"
c() { local name=$1; shift; echo "== $name: $*" >> commands.log; "$@" > "$name.stdout" 2> "$name.stderr"; echo "rc=$?" >> "$name.stdout"; }
c run_default $BIN run
c run_field $BIN run field.toml
c run_partial $BIN run partial.toml
c run_input $BIN run input.toml --json
c simulate $BIN simulate partial.toml
c plan_default $BIN plan
c plan_field $BIN plan field.toml --json
c light_fast $BIN light foreign.vdb l_fast.vdb --json
c light_conv $BIN light foreign.vdb l_conv.vdb --mode converged --bands 2 --albedo 0.8 --tolerance 1e-3
c light_scene $BIN light foreign.vdb l_scene.vdb --scene partial.toml --sun 0.3,-0.2,1 --g 0.5
c render_png $BIN render l_fast.vdb -o r1.png --size 64x48 --json
c render_exr $BIN render l_conv.vdb -o r2.exr --frames 3 --interpolation nearest --padding 1 --size 48x48
c render_ref $BIN render l_scene.vdb -o r3.png --reference --depth none --size 40x40 --save-spectra s.cuspec
c render_spec $BIN render s.cuspec -o r4.png --direction 1,0,0 --size 40x40 --exposure 2
c conv_vdb $BIN convert cumulus_default.vdb c1.vdb --grid density --rename density=cloud --half --prune 1e-4
c conv_vs $BIN convert partial.vdb c2.vdb --voxel-size 160
c conv_npy $BIN convert partial.vdb c3.npy --grid temperature
c conv_raw $BIN convert partial.vdb c4.raw --grid density
c conv_back $BIN convert c4.raw c5.vdb
c conv_foreign $BIN convert foreign.vdb c6.vdb --grid temperature
c info $BIN info --json cumulus_default.vdb field_west.vdb foreign.vdb
c scene $BIN scene
