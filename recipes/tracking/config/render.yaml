# python recipes/tracking/render.py run=<run folder or clip_states.pt>
run: null
out: null            # null: <run>/tracking.mp4
width: 320           # pixels per row panel
height: 240
stride: 2            # every 2nd saved state: 25 frames/s, real time
references: null     # null: every saved reference
progress: true
hydra:
  run:
    dir: ${oc.env:TMPDIR,/tmp}/tkoop-render
  output_subdir: null
