# The paper's scripted COMAN teacher (task.name picks hand-shaking or striking; task.* its settings)
kind: teacher
name: coman_teacher
