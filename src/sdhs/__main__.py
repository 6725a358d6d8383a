from sdhs._console import main

main()
