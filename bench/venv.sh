# Sourced by the comparison scripts: `bench_python NAME PACKAGE...` creates (once) the
# virtual environment target/NAME with the packages and prints its python.
bench_python() {
    local venv="target/$1"
    shift
    if [ ! -x "$venv/bin/python" ]; then
        python3 -m venv "$venv" >&2
        "$venv/bin/pip" install --quiet "$@" >&2
    fi
    echo "$venv/bin/python"
}
