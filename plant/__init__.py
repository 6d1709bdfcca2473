"""The physical plant: the two-link direct-drive arm, the workpiece it touches, the contact
between them and the force sensor's analog front end. The core is pure maths; nothing in
this package sleeps, talks IPC or reads a clock."""
