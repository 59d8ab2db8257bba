from irl.tools.cli import main

main()
