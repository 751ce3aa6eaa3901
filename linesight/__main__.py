from linesight.cli import main

main()
