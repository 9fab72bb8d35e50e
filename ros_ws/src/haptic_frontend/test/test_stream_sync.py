"""The view's resync of stateful channels (web/src/stream_sync.js), under node's test runner.

The logic that keeps the browser's scene and tooth whole when the bridge's queue drops a
message is plain JavaScript without DOM or three.js; node runs its tests here so that the
repository's one test command covers it (node is needed by ``make setup`` anyway)."""

from pathlib import Path
import shutil
import subprocess

WEB = Path(__file__).resolve().parents[1] / 'web'


def test_stream_sync_under_node():
    node = shutil.which('node')
    assert node, 'node is needed (make setup builds the view with it)'
    done = subprocess.run([node, '--test', str(WEB / 'test' / 'stream_sync.test.mjs')],
                          capture_output=True, text=True, timeout=120, cwd=WEB)
    assert done.returncode == 0, done.stdout[-4000:] + done.stderr[-2000:]
    assert '# pass 5' in done.stdout and '# fail 0' in done.stdout, done.stdout[-2000:]
