id: bad-field
title: An invalid definition (test)
pages: [drive, teleport]
