id: code-only
title: A code exercise (test)
instructions: Write your program in the exercise folder.
pages: [code]
