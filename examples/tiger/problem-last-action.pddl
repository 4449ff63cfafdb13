(define (problem tiger-last-action-instance)
  (:domain tiger-last-action)
  (:init-belief
    (oneof
      (and (tiger-at d_left) (not (tiger-at d_right)))
      (and (not (tiger-at d_left)) (tiger-at d_right)))
  )
  (:goal (door-opened))
  (:metric maximize (total-reward))
)
