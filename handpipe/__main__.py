from handpipe.cli import run; run()
