(define (problem tiger-classic-instance)
  (:domain tiger-classic)
  (:init-belief
    (joint 0.5 (and (tiger-at d_left) (not (tiger-at d_right))))
    (joint 0.5 (and (not (tiger-at d_left)) (tiger-at d_right))))
  (:metric maximize (total-reward)))
