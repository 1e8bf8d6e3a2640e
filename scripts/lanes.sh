# Stage timing and side-by-side lanes for scripts/demo.sh (sourced; bash).
#
#   timings_init FILE         start the stage table (name<TAB>seconds lines) in FILE
#   stage NAME                close the current stage of this lane, open NAME ("" closes only)
#   lane TAG FUNCTION         run FUNCTION in the background, every output line prefixed "[TAG] "
#   join_lanes BLOCK          wait for every lane; append their stages (in lane order) and BLOCK's
#                             wall time to the table; fail if any lane failed
#   timings_table OUT TOTAL   write the markdown table of every stage and the TOTAL to OUT
#
# Why lanes: the demo's stages after the tokenizer (the generator; the motion predictor) read
# only the codec and the packets, and the teacher and the evaluator only the corpus and the text
# features, and each of those runs on one thread: two of them side by side use both cores. A lane
# is a subshell with `set -e` of its own; its stages go to a table of its own, merged by
# join_lanes, so the table reads lane by lane whatever order the stages ended in. Its output
# goes through a pipe (prefixed), so the commands print periodic log lines instead of bars.

_STAGE=""
_STAGE_T0=0
_STAGE_FILE=""
_BLOCK_T0=0
_LANE_TAGS=()
_LANE_PIDS=()

timings_init() {
    _STAGE_FILE=$1
    mkdir -p "$(dirname "$_STAGE_FILE")"
    : > "$_STAGE_FILE"
}

stage() {
    if [ -n "$_STAGE" ]; then
        printf '%s\t%s\n' "$_STAGE" $(($(date +%s) - _STAGE_T0)) >> "$_STAGE_FILE"
    fi
    _STAGE=${1:-}
    _STAGE_T0=$(date +%s)
}

lane() {
    local tag=$1 fn=$2
    if [ ${#_LANE_TAGS[@]} -eq 0 ]; then
        stage ""  # the lanes' stages are timed inside them
        _BLOCK_T0=$(date +%s)
    fi
    rm -f "$_STAGE_FILE.$tag" "$_STAGE_FILE.$tag.status"
    (
        echo "$BASHPID" > "$_STAGE_FILE.$tag.pid"
        set +e
        export PYTHONUNBUFFERED=1  # line by line through the prefixing pipe
        (
            set -e
            _STAGE=""
            _STAGE_FILE="$_STAGE_FILE.$tag"
            : > "$_STAGE_FILE"
            "$fn"
            stage ""
        )
        echo $? > "$_STAGE_FILE.$tag.status"
    ) 2>&1 | sed -u "s/^/[$tag] /" &
    _LANE_TAGS+=("$tag")
    _LANE_PIDS+=($!)
    # a script's background jobs ignore Ctrl-C: stop the lanes when the script stops
    trap '_kill_lanes; exit 130' INT
    trap '_kill_lanes; exit 143' TERM
    trap _kill_lanes EXIT
}

_kill_tree() {
    local child
    for child in $(pgrep -P "$1" 2>/dev/null); do
        _kill_tree "$child"
    done
    kill -TERM "$1" 2>/dev/null || true
}

_kill_lanes() {
    local tag
    for tag in "${_LANE_TAGS[@]}"; do
        [ -f "$_STAGE_FILE.$tag.pid" ] && _kill_tree "$(cat "$_STAGE_FILE.$tag.pid")"
    done
    return 0
}

join_lanes() {
    local block=$1 failed=() i tag
    for i in "${!_LANE_PIDS[@]}"; do
        wait "${_LANE_PIDS[$i]}" || true
    done
    for tag in "${_LANE_TAGS[@]}"; do
        [ -f "$_STAGE_FILE.$tag" ] && cat "$_STAGE_FILE.$tag" >> "$_STAGE_FILE"
        if [ "$(cat "$_STAGE_FILE.$tag.status" 2>/dev/null || echo 1)" != 0 ]; then
            failed+=("$tag")
        fi
        rm -f "$_STAGE_FILE.$tag" "$_STAGE_FILE.$tag.status" "$_STAGE_FILE.$tag.pid"
    done
    printf '%s\t%s\n' "$block" $(($(date +%s) - _BLOCK_T0)) >> "$_STAGE_FILE"
    _LANE_TAGS=()
    _LANE_PIDS=()
    if [ ${#failed[@]} -gt 0 ]; then
        echo "FAILED: lane ${failed[*]} (its output above is prefixed [${failed[0]}])" >&2
        return 1
    fi
}

timings_table() {
    local out=$1 total=$2
    {
        echo "| stage | seconds |"
        echo "|---|---|"
        while IFS=$'\t' read -r name seconds; do
            echo "| $name | $seconds |"
        done < "$_STAGE_FILE"
        echo "| total | $total |"
    } > "$out.tmp"
    mv "$out.tmp" "$out"
}
