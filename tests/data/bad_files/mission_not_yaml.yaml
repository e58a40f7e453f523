name: [unclosed
trajectory: {type: hover
