id: desktop-tools
title: A desktop exercise (test)
instructions: Use the terminal and the file manager on the desktop.
pages: [desktop]
tools: [terminal, file-manager]
