from covcli.cli import main

main()
